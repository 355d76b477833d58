"""The store's errors: typed, each carrying its data as attributes (callers catch the type
and read the fields; no message is ever parsed back)."""

from __future__ import annotations

from homegrasp.schemas.records import LockRecord


class StoreError(Exception):
    """Base of every error the store raises about a root's contents or its use."""


class RootError(StoreError, ValueError):
    """A dataset root that cannot be used as asked (unknown URL scheme, read-only backend, ...)."""


class InvalidKey(StoreError, ValueError):
    """A unit key outside ``[A-Za-z0-9._-]`` or starting with '.'."""

    def __init__(self, key: str):
        self.key = key
        super().__init__(f"invalid unit key {key!r}: use [A-Za-z0-9._-], not starting with '.'")


class UnitCorrupt(StoreError, ValueError):
    """A committed unit's data is missing or does not match the digest of its done record.

    ``path``: where the unit is (local path or URL); ``reason``: what does not match."""

    def __init__(self, path: str, reason: str):
        self.path = path
        self.reason = reason
        super().__init__(f"{path}: {reason}")


class NotCommitted(StoreError, FileNotFoundError):
    """A unit asked for by key has no (readable) done record naming its data."""

    def __init__(self, root: str, stage: str, key: str, detail: str = "is not committed (no readable done record)"):
        self.root, self.stage, self.key = root, stage, key
        super().__init__(f"{root}: {stage}/{key} {detail}")


class CommitRace(StoreError, RuntimeError):
    """Concurrent attempts of one unit kept replacing each other's records (bounded retries ran out)."""

    def __init__(self, stage: str, key: str):
        self.stage, self.key = stage, key
        super().__init__(f"could not commit {stage}/{key}: concurrent writers keep racing")


class NonDeterministicUnit(StoreError, RuntimeError):
    """Two attempts of a unit with the same fingerprint produced different data: the stage is
    not deterministic. ``committed`` / ``attempted``: the two digests."""

    def __init__(self, stage: str, key: str, committed: str, attempted: str):
        self.stage, self.key, self.committed, self.attempted = stage, key, committed, attempted
        super().__init__(f"{stage}/{key}: two attempts produced different data ({committed[:16]}… committed, "
                         f"{attempted[:16]}… now): the stage is not deterministic")


class LockHeld(StoreError, RuntimeError):
    """Another live run writes to this root. ``holder`` is its lock record, or None when
    contenders kept racing for the lock (bounded retries ran out)."""

    def __init__(self, root: str, holder: LockRecord | None, age_s: float = 0.0):
        self.root, self.holder, self.age_s = root, holder, age_s
        if holder is None:
            super().__init__(f"root {root}: could not acquire the lock: contenders keep racing")
        else:
            super().__init__(f"root {root} is locked by run {holder.run_id} (pid {holder.pid} on {holder.host}, "
                             f"heartbeat {age_s:.0f} s ago)")
