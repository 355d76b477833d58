"""What the engine, the workers, the checker and the tools ask of a dataset root: the
``Store`` protocol. ``open_store`` (``pipeline.store``) returns the backend for a root:
``LocalStore`` (a local or shared-filesystem directory, ``local.py``) or ``ObjectStore``
(a writable fsspec URL such as ``s3://bucket/prefix``, ``object_store.py``).

Metadata files are addressed by their path relative to the root ('/'-separated). Errors
are the typed ones of ``errors.py``.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Protocol

from homegrasp.schemas.records import DoneRecord, FailureRecord

from .errors import UnitCorrupt
from .lock import RunLock
from .records import DoneEntry

CommitStatus = Literal["committed", "duplicate"]


class LogSink(Protocol):
    """Where a run's JSON-lines log goes: ``write`` a line, ``flush`` at the end of each stage
    (an object store uploads the whole log then: objects cannot be appended), ``close`` last."""

    def write(self, line: str) -> None: ...

    def flush(self) -> None: ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class UnitCopy:
    """One committed unit as a reader that needs local files gets it (``Store.unit_copies``):
    ``record_text`` its done record (None when absent, or when ``record_indexed``), ``path`` a
    local directory holding the unit (None when there is none to hand out), ``verified``
    whether ``path`` was already checked against the record's digest, ``error`` why the data
    could not be handed out (missing, digest mismatch), and ``local_bytes`` the bytes of local
    copies the store holds while this one is in use (0 for a unit read in place).

    Object-store roots also set ``url`` (where the unit's data is, for messages),
    ``record_indexed`` (the done record is the one the stage's index holds, by its ETag, so it
    parsed; its text was not fetched) and, for a unit read with ``read_data=False``,
    ``listed``: its objects were compared with the record's commit-time ``objects`` in the
    bucket listing instead of being downloaded (``path`` None); ``object_errors`` then names
    each object that is missing, of another size, changed (another ETag) or unexpected."""

    key: str
    record_text: str | None
    path: Path | None
    verified: bool = False
    error: UnitCorrupt | None = None
    local_bytes: int = 0
    url: str = ""
    record_indexed: bool = False
    listed: bool = False
    object_errors: tuple[UnitCorrupt, ...] = ()


class Store(Protocol):
    """The bookkeeping of one dataset root (see the package docstring for the layout)."""

    @property
    def url(self) -> str:
        """The root as given (a local path or a URL): what zarr opens and messages show."""
        ...

    @property
    def shared_url(self) -> str:
        """The root as a process elsewhere (a pool worker, a Ray node) opens it: an absolute
        path or the URL."""
        ...

    def location(self, rel: str) -> str:
        """The root-relative ``rel`` as a local path or URL (for messages and zarr)."""
        ...

    # -- metadata files ----------------------------------------------------------------
    def read_text(self, rel: str) -> str | None:
        """The text of a root-relative file, or None when absent."""
        ...

    def write_json(self, rel: str, payload: dict) -> None:
        """Write (or replace) a root-relative JSON file; readers see the old or the new one whole."""
        ...

    def list_names(self, rel_dir: str, suffix: str = ".json") -> list[str]:
        """Sorted file names (without ``suffix``) directly in a root-relative folder."""
        ...

    def exists(self) -> bool:
        """The root holds homegrasp bookkeeping."""
        ...

    # -- done and failure records -------------------------------------------------------
    def done_stages(self) -> list[str]:
        """Stages that have done records."""
        ...

    def stages_with_records(self) -> list[str]:
        """Stages that have done or failure records."""
        ...

    def read_done(self, stage: str, key: str) -> DoneRecord | None:
        """The unit's done record; None when absent or unreadable (the checker reports those)."""
        ...

    def done_records(self, stage: str) -> dict[str, DoneRecord]:
        """Every readable done record of ``stage``, by key."""
        ...

    def done_index(self, stage: str) -> dict[str, DoneEntry]:
        """Fingerprint, digest and duration of every readable done record of ``stage``, by key
        (the driver's compact view: a few hundred bytes per unit)."""
        ...

    def save_done_index(self, stage: str) -> None:
        """Persist what the last ``done_index`` of ``stage`` read, for the next readers (an object
        store's ETag-validated index; nothing on a local root). The writer run only."""
        ...

    def committed_keys(self, stage: str, expected: dict[str, str] | None = None) -> list[str]:
        """Keys with a done record (and, if ``expected`` is given, the expected fingerprint)."""
        ...

    def write_failure(self, rec: FailureRecord) -> None: ...

    def clear_failure(self, stage: str, key: str) -> None: ...

    def failures(self, stage: str) -> dict[str, FailureRecord]:
        """Every readable failure record of ``stage``, by key."""
        ...

    def dataset_digest(self, stages: list[str] | None = None) -> tuple[str, int]:
        """Content digest over the done records (stage, key, fingerprint, digest), sorted, and
        the number of units: the same on either backend."""
        ...

    # -- units ---------------------------------------------------------------------------
    def unit_url(self, stage: str, key: str, record: DoneRecord | None = None) -> str:
        """Where zarr (or fsspec) reads the committed unit: a local path or a URL."""
        ...

    def has_unit(self, stage: str, key: str, record: DoneRecord) -> bool:
        """The unit ``record`` describes is present (its data, not only its record)."""
        ...

    def unit_dir(self, stage: str, key: str) -> Path:
        """A local directory holding the committed unit: the unit itself (local root; check
        ``has_unit``), or a local copy verified against its done record (object store:
        ``NotCommitted`` without a readable record, ``UnitCorrupt`` when the data does not
        match it)."""
        ...

    def unit_copies(self, stage: str, keys: list[str] | None, window_bytes: int,
                    read_data: bool = True) -> Iterator[UnitCopy]:
        """The units ``keys`` (None: every unit with a done record) of ``stage`` one by one, as local directories valid until the next
        one is taken: a local root's units in place (not verified); an object store's fetched
        in batches of about ``window_bytes`` (concurrently, digest-verified) into a temporary
        directory that is removed once the batch is consumed, so the local disk in use stays
        within one batch (or one unit larger than it) however large the root.

        ``read_data=False`` (a reader that needs no bytes, only that the data is the committed
        data): an object store compares each unit's objects in one listing of the stage with the
        sizes and ETags its done record holds from the commit (``UnitCopy.listed``), and
        downloads only units whose record holds none (committed before records carried them,
        or by a backend whose listings give no ETag). A local root reads in place either way."""
        ...

    def limit_input_cache(self, limit_bytes: int) -> None:
        """Bound the host's input cache (``engine.worker_cache_bytes``) for the next trim."""
        ...

    def release_inputs(self) -> None:
        """End the use of the local unit copies ``unit_dir`` handed out (an object store's host
        input cache may then evict them, down to ``engine.worker_cache_bytes``)."""
        ...

    def verify_unit(self, stage: str, key: str) -> None:
        """Check the committed data against its done record's digest, read from the root now
        (no cached copy): ``UnitCorrupt`` when it does not match, ``NotCommitted`` without a
        readable record."""
        ...

    def new_tmp_dir(self, stage: str, key: str) -> Path:
        """A private, empty local directory for one attempt of a unit."""
        ...

    def commit(self, tmp: Path, record: DoneRecord) -> CommitStatus:
        """Make the attempt in ``tmp`` the unit, atomically, and write its done record (last).

        Returns "committed", or "duplicate" when an identical unit (same fingerprint and
        digest) was already committed by another attempt (e.g. a Ray retry of a task whose
        first run finished on a lost node). ``NonDeterministicUnit`` when a record of the same
        fingerprint names other data (the stage is not deterministic; nothing is overwritten);
        ``CommitRace`` when concurrent attempts kept racing."""
        ...

    def clean_tmp(self, stage: str) -> int:
        """Delete the attempts of ``stage`` that no done record names; returns how many (the
        object store counts them). Only while holding the lock, with no unit of ``stage`` in
        flight."""
        ...

    # -- the writer run ------------------------------------------------------------------
    def check_writable(self, one_process: bool) -> None:
        """Raise ``RootError`` when a writer cannot use this root, before anything is written:
        a read-only backend, or one that lives in this process (``memory://``) while units
        run in other processes (``one_process`` False)."""
        ...

    def lock(self, run_id: str, stale_after_s: float, heartbeat_s: float) -> RunLock:
        """The single-writer lock of this root for the run ``run_id`` (not yet acquired)."""
        ...

    def open_log(self, rel: str) -> LogSink:
        """The sink of a run's JSON-lines log at the root-relative ``rel``."""
        ...
