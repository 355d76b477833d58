"""A dataset root in a local (or shared-filesystem) directory.

A unit is written into ``<root>/<stage>/.tmp/<key>.<nonce>/``, renamed into place at
``<root>/<stage>/<key>/``, then its done record is written (atomically, via rename), so a
reader never sees a partial unit. The lock is a ``FileLock``; the run log is appended line
by line.
"""

from __future__ import annotations

import os
import shutil
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import IO

from homegrasp.schemas.layout import done_relpath, unit_relpath
from homegrasp.schemas.records import DoneRecord

from .digest import verify_digest
from .errors import CommitRace, NonDeterministicUnit, NotCommitted
from .lock import FileLock, RunLock
from .protocol import CommitStatus, UnitCopy
from .records import RecordKeeping, done_payload, json_bytes
from .roots import META, check_key


def write_json_atomic(path: Path, payload: dict) -> None:
    """Write a JSON file through a temporary sibling and a rename (readers see it whole)."""
    write_bytes_atomic(path, json_bytes(payload))


def write_bytes_atomic(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}")
    tmp.write_bytes(data)
    os.replace(tmp, path)


class _AppendedLog:
    """A run log appended line by line (line-buffered)."""

    def __init__(self, path: Path):
        path.parent.mkdir(parents=True, exist_ok=True)
        self._f: IO[str] = path.open("a", buffering=1)

    def write(self, line: str) -> None:
        self._f.write(line)

    def flush(self) -> None:
        self._f.flush()

    def close(self) -> None:
        self._f.close()


class LocalStore(RecordKeeping):
    """The bookkeeping of a local root. ``root`` and ``meta`` are its paths; ``url`` is the
    root as given (what zarr opens, what messages show)."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self.url = str(self.root)

    @property
    def meta(self) -> Path:
        return self.root / META

    @property
    def shared_url(self) -> str:
        return str(self.root.resolve())

    def location(self, rel: str) -> str:
        return str(self.root / rel)

    # -- metadata files ---------------------------------------------------------------
    def read_text(self, rel: str) -> str | None:
        try:
            return (self.root / rel).read_text()
        except FileNotFoundError:
            return None

    def read_many(self, rels: list[str]) -> dict[str, str]:
        return {r: t for r in rels if (t := self.read_text(r)) is not None}

    def write_json(self, rel: str, payload: dict) -> None:
        write_json_atomic(self.root / rel, payload)

    def create_json(self, rel: str, payload: dict) -> bool:
        """Create a root-relative JSON file only if it does not exist (``O_EXCL``); False if it does."""
        path = self.root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            return False
        with os.fdopen(fd, "wb") as f:
            f.write(json_bytes(payload))
        return True

    def delete(self, rel: str) -> None:
        (self.root / rel).unlink(missing_ok=True)

    def list_names(self, rel_dir: str, suffix: str = ".json") -> list[str]:
        folder = self.root / rel_dir
        names = [p.name for p in folder.iterdir() if p.is_file()] if folder.is_dir() else []
        return sorted(n[: -len(suffix)] for n in names if n.endswith(suffix) and not n.startswith("."))

    def list_folder(self, rel_dir: str) -> list[str]:
        folder = self.root / rel_dir
        return [p.name for p in folder.iterdir() if p.is_dir()] if folder.is_dir() else []

    def exists(self) -> bool:
        return self.meta.is_dir()

    # -- units --------------------------------------------------------------------------
    def unit_relpath(self, stage: str, key: str, record: DoneRecord | None = None) -> str:
        """The committed unit's path relative to the root (``<stage>/<key>``)."""
        return unit_relpath(stage, check_key(key))

    def unit_url(self, stage: str, key: str, record: DoneRecord | None = None) -> str:
        return self.location(self.unit_relpath(stage, key))

    def has_unit(self, stage: str, key: str, record: DoneRecord) -> bool:
        return self.unit_dir(stage, key).exists()

    def unit_dir(self, stage: str, key: str) -> Path:
        """The committed unit itself (its directory may be absent: check ``has_unit``)."""
        return self.root / stage / check_key(key)

    def unit_copies(self, stage: str, keys: list[str] | None, window_bytes: int = 0,
                    read_data: bool = True) -> Iterator[UnitCopy]:
        """The units in place (a missing directory is ``path`` None); digests are the reader's to
        check (``read_data`` changes nothing: the data is at hand)."""
        for key in self.list_names(f"{META}/done/{stage}") if keys is None else keys:
            udir = self.unit_dir(stage, key)
            yield UnitCopy(key=key, record_text=self.read_text(done_relpath(stage, check_key(key))),
                           path=udir if udir.is_dir() else None)

    def save_done_index(self, stage: str) -> None:
        """No index: a local root's records are read directly."""

    def limit_input_cache(self, limit_bytes: int) -> None:
        """No input cache: a local root's units are read in place."""

    def release_inputs(self) -> None:
        """Nothing to release: a local root's units are read in place."""

    def verify_unit(self, stage: str, key: str) -> None:
        rec = self.read_done(stage, key)
        if rec is None:
            raise NotCommitted(self.url, stage, key)
        verify_digest(self.unit_dir(stage, key), rec.digest, self.unit_url(stage, key))

    def new_tmp_dir(self, stage: str, key: str) -> Path:
        path = self.root / stage / ".tmp" / f"{check_key(key)}.{uuid.uuid4().hex[:12]}"
        path.mkdir(parents=True)
        return path

    def commit(self, tmp: Path, record: DoneRecord) -> CommitStatus:
        """Rename ``tmp`` into ``<stage>/<key>``, then write the done record. An older unit
        there (another configuration, or a crash between rename and record) is moved away
        first; an identical one committed by another attempt makes this one a duplicate."""
        final = self.unit_dir(record.stage, record.key)
        done = self.root / done_relpath(record.stage, record.key)
        for _ in range(5):
            existing = self.read_done(record.stage, record.key)
            if final.exists():
                if existing and existing.fingerprint == record.fingerprint:
                    shutil.rmtree(tmp, ignore_errors=True)
                    if existing.digest != record.digest:
                        raise NonDeterministicUnit(record.stage, record.key, existing.digest, record.digest)
                    return "duplicate"
                # Stale output of an older configuration, or a crash between rename and
                # done record: its record (if any) no longer matches, so it is not data.
                done.unlink(missing_ok=True)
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
            write_json_atomic(done, done_payload(record))
            return "committed"
        raise CommitRace(record.stage, record.key)

    def clean_tmp(self, stage: str) -> int:
        """Delete ``<stage>/.tmp`` (killed attempts); returns 0 (they are not counted)."""
        shutil.rmtree(self.root / stage / ".tmp", ignore_errors=True)
        return 0

    # -- the writer run -----------------------------------------------------------------
    def check_writable(self, one_process: bool) -> None:
        """A local directory is writable by any number of processes (errors show on first write)."""

    def lock(self, run_id: str, stale_after_s: float = 60.0, heartbeat_s: float = 5.0) -> RunLock:
        return FileLock(self, self.root, run_id, stale_after_s, heartbeat_s)

    def open_log(self, rel: str) -> _AppendedLog:
        return _AppendedLog(self.root / rel)
