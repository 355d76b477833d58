"""The dataset root on disk: unit directories, atomic commits, done/failure records, lock.

Layout (see also ``homegrasp layout``)::

    <root>/zarr.json                      root group; attrs = schemas.records.RootAttrs
    <root>/<stage>/zarr.json              one group per stage
    <root>/<stage>/<key>/                 one committed unit (a Zarr group or plain files)
    <root>/<stage>/.tmp/<key>.<nonce>/    private, in-progress attempts (never read)
    <root>/_homegrasp/done/<stage>/<key>.json      DoneRecord
    <root>/_homegrasp/failures/<stage>/<key>.json  FailureRecord
    <root>/_homegrasp/manifests/<stage>.<hash>.json  committed inputs handed to a stage's units
    <root>/_homegrasp/logs/<run_id>.jsonl  one JSON-lines log per run (written by its driver only)
    <root>/_homegrasp/lock.json           the single writer run's lock

A unit is committed iff its done record exists *and* its fingerprint is the one the
current configuration expects; directories without such a record are ignored and
redone. Commit order: write into ``.tmp``, rename into place, then write the done
record (atomically, via rename), so a reader never sees a partial unit.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import socket
import threading
import time
import uuid
from pathlib import Path

from homegrasp.schemas.records import DoneRecord, FailureRecord, LockRecord

META = "_homegrasp"
_SAFE = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789._-")


def check_key(key: str) -> str:
    if not key or set(key) - _SAFE or key.startswith("."):
        raise ValueError(f"invalid unit key {key!r}: use [A-Za-z0-9._-], not starting with '.'")
    return key


def digest_dir(path: Path) -> str:
    """sha256 over every file below ``path``: relative posix path, size and content, sorted."""
    h = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file())
    for p in files:
        rel = p.relative_to(path).as_posix()
        data = p.read_bytes()
        h.update(f"{rel}\0{len(data)}\0".encode())
        h.update(hashlib.sha256(data).digest())
    return h.hexdigest()


def write_json_atomic(path: Path, payload: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}")
    tmp.write_text(json.dumps(payload, sort_keys=True, indent=1))
    os.replace(tmp, path)


class Store:
    """Bookkeeping of one dataset root (a local or shared-filesystem directory)."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self.meta = self.root / META

    # -- paths --------------------------------------------------------------------
    def unit_dir(self, stage: str, key: str) -> Path:
        return self.root / stage / check_key(key)

    def done_path(self, stage: str, key: str) -> Path:
        return self.meta / "done" / stage / f"{check_key(key)}.json"

    def failure_path(self, stage: str, key: str) -> Path:
        return self.meta / "failures" / stage / f"{check_key(key)}.json"

    def new_tmp_dir(self, stage: str, key: str) -> Path:
        path = self.root / stage / ".tmp" / f"{check_key(key)}.{uuid.uuid4().hex[:12]}"
        path.mkdir(parents=True)
        return path

    # -- records ------------------------------------------------------------------
    def read_done(self, stage: str, key: str) -> DoneRecord | None:
        path = self.done_path(stage, key)
        try:
            return DoneRecord.model_validate_json(path.read_text())
        except FileNotFoundError:
            return None
        except ValueError:
            return None  # a corrupted record counts as not done; the checker reports it

    def done_records(self, stage: str) -> dict[str, DoneRecord]:
        out: dict[str, DoneRecord] = {}
        folder = self.meta / "done" / stage
        if folder.is_dir():
            for p in sorted(folder.glob("*.json")):
                rec = self.read_done(stage, p.stem)
                if rec is not None:
                    out[p.stem] = rec
        return out

    def committed_keys(self, stage: str, expected: dict[str, str] | None = None) -> list[str]:
        """Keys with a done record (and, if ``expected`` is given, the expected fingerprint)."""
        recs = self.done_records(stage)
        if expected is None:
            return sorted(recs)
        return sorted(k for k, r in recs.items() if expected.get(k) == r.fingerprint)

    def write_failure(self, rec: FailureRecord) -> None:
        write_json_atomic(self.failure_path(rec.stage, rec.key), rec.model_dump(mode="json"))

    def clear_failure(self, stage: str, key: str) -> None:
        self.failure_path(stage, key).unlink(missing_ok=True)

    def failures(self, stage: str) -> dict[str, FailureRecord]:
        out: dict[str, FailureRecord] = {}
        folder = self.meta / "failures" / stage
        if folder.is_dir():
            for p in sorted(folder.glob("*.json")):
                try:
                    out[p.stem] = FailureRecord.model_validate_json(p.read_text())
                except (ValueError, FileNotFoundError):
                    continue
        return out

    # -- commit -------------------------------------------------------------------
    def commit(self, tmp: Path, record: DoneRecord) -> str:
        """Move ``tmp`` into place as the unit and write its done record.

        Returns "committed", or "duplicate" when an identical unit (same fingerprint
        and digest) was already committed by another attempt (e.g. a Ray retry of a
        task whose first run finished on a lost node).
        """
        final = self.unit_dir(record.stage, record.key)
        for _ in range(5):
            existing = self.read_done(record.stage, record.key)
            if final.exists():
                if existing and existing.fingerprint == record.fingerprint and existing.digest == record.digest:
                    shutil.rmtree(tmp, ignore_errors=True)
                    return "duplicate"
                # Stale output of an older configuration, or a crash between rename and
                # done record: its record (if any) no longer matches, so it is not data.
                self.done_path(record.stage, record.key).unlink(missing_ok=True)
                trash = final.parent / ".tmp" / f"{record.key}.stale.{uuid.uuid4().hex[:12]}"
                try:
                    os.rename(final, trash)
                except FileNotFoundError:
                    continue
                shutil.rmtree(trash, ignore_errors=True)
            try:
                os.rename(tmp, final)
            except OSError:
                continue  # another attempt renamed first; re-examine
            write_json_atomic(self.done_path(record.stage, record.key), record.model_dump(mode="json"))
            return "committed"
        raise RuntimeError(f"could not commit {record.stage}/{record.key}: concurrent writers keep racing")

    def clean_tmp(self, stage: str) -> None:
        shutil.rmtree(self.root / stage / ".tmp", ignore_errors=True)

    # -- digest -------------------------------------------------------------------
    def dataset_digest(self, stages: list[str] | None = None) -> tuple[str, int]:
        """Content digest over all done records (stage, key, output digest), sorted.

        Independent of timing, host names and worker count. Returns (digest, units).
        """
        h = hashlib.sha256()
        n = 0
        done_root = self.meta / "done"
        names = stages if stages is not None else sorted(p.name for p in done_root.iterdir()) if done_root.is_dir() else []
        for stage in sorted(names):
            for key, rec in sorted(self.done_records(stage).items()):
                h.update(f"{stage}\0{key}\0{rec.fingerprint}\0{rec.digest}\n".encode())
                n += 1
        return h.hexdigest(), n


class LockHeld(RuntimeError):
    """Another live run writes to this root."""


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class RunLock:
    """One writer run per root: an O_EXCL lock file with owner and heartbeat.

    A lock is stale when its heartbeat is older than ``stale_after_s`` or when its
    owner ran on this host and is dead. Takeover renames the stale file away first
    (only one contender's rename can succeed), then creates a fresh lock.
    """

    def __init__(self, store: Store, run_id: str, stale_after_s: float = 60.0, heartbeat_s: float = 5.0):
        self.path = store.meta / "lock.json"
        self.run_id = run_id
        self.stale_after_s = stale_after_s
        self.heartbeat_s = heartbeat_s
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.took_over_from: LockRecord | None = None

    def _record(self, started: float) -> LockRecord:
        return LockRecord(run_id=self.run_id, host=socket.gethostname(), pid=os.getpid(), started=started,
                          heartbeat=time.time())

    def _read(self) -> LockRecord | None:
        try:
            return LockRecord.model_validate_json(self.path.read_text())
        except FileNotFoundError:
            return None
        except ValueError:
            # Half-written by a killed owner: treat as stale once old enough.
            age = time.time() - self.path.stat().st_mtime
            return LockRecord(run_id="?", host="?", pid=0, started=0.0, heartbeat=time.time() - age)

    def _is_stale(self, rec: LockRecord) -> bool:
        if time.time() - rec.heartbeat > self.stale_after_s:
            return True
        return rec.host == socket.gethostname() and rec.pid != os.getpid() and not _pid_alive(rec.pid)

    def acquire(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        for _ in range(10):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                rec = self._read()
                if rec is None:
                    continue
                if not self._is_stale(rec):
                    raise LockHeld(f"root is locked by run {rec.run_id} (pid {rec.pid} on {rec.host}, "
                                   f"heartbeat {time.time() - rec.heartbeat:.0f} s ago)") from None
                try:
                    os.rename(self.path, self.path.with_name(f"lock.stale.{uuid.uuid4().hex[:8]}.json"))
                    self.took_over_from = rec
                except FileNotFoundError:
                    pass
                continue
            with os.fdopen(fd, "w") as f:
                f.write(self._record(time.time()).model_dump_json())
            self._started = time.time()
            self._thread = threading.Thread(target=self._beat, daemon=True, name="homegrasp-lock-heartbeat")
            self._thread.start()
            for stale in self.path.parent.glob("lock.stale.*.json"):
                stale.unlink(missing_ok=True)
            return
        raise LockHeld("could not acquire the lock: contenders keep racing")

    def _beat(self) -> None:
        while not self._stop.wait(self.heartbeat_s):
            rec = self._read()
            if rec is None or rec.run_id != self.run_id:
                return  # lost the lock (taken over): stop beating; release() will not delete it
            write_json_atomic(self.path, self._record(self._started).model_dump(mode="json"))

    def release(self) -> None:
        self._stop.set()
        if self._thread:
            self._thread.join(timeout=2)
        rec = self._read()
        if rec is not None and rec.run_id == self.run_id:
            self.path.unlink(missing_ok=True)

    def __enter__(self) -> RunLock:
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()
