"""One writer run per root: a lock record (``schemas.records.LockRecord``) with owner and
heartbeat, taken over when stale. Two algorithms behind one interface (``RunLock``):

- ``FileLock`` (local root, ``_homegrasp/lock.json``): an ``O_EXCL`` lock file; takeover
  renames the stale file away first, under an ``O_EXCL`` takeover guard and only if the file
  still holds the record judged stale (so a slower contender never moves the fresh lock of
  the faster one), then creates a fresh lock (only one create can succeed).
- ``GenerationLock`` (object-store root; no rename there): locks are generations
  ``_homegrasp/lock/<n>.json``, each created with a conditional create. The newest
  generation is the lock; taking over a stale generation n means creating n+1, which only
  one contender can do; the winner then deletes the older generations. The old owner, seeing
  a newer generation, stops beating and does not delete the new lock on release.

A lock is stale when its heartbeat is older than ``stale_after_s`` or when its owner ran on
this host and is dead. The owner rewrites its record every ``heartbeat_s`` (a daemon thread)
and deletes it on release.
"""

from __future__ import annotations

import os
import socket
import threading
import time
import uuid
from abc import ABC, abstractmethod
from pathlib import Path
from typing import Protocol

from homegrasp.schemas.records import LockRecord

from .errors import LockHeld, RootError, StoreError
from .roots import META

TAKE_TRIES = 50  # looks at the lock before giving up (each a create, a read, perhaps a takeover)
GUARD_WAIT_S = 0.01  # wait of a contender that finds another one taking over (s)


class LockFiles(Protocol):
    """The metadata-file operations a lock needs of its root (both backends have them)."""

    @property
    def url(self) -> str: ...

    def read_text(self, rel: str) -> str | None: ...

    def create_json(self, rel: str, payload: dict) -> bool: ...

    def write_json(self, rel: str, payload: dict) -> None: ...

    def delete(self, rel: str) -> None: ...

    def list_names(self, rel_dir: str, suffix: str = ".json") -> list[str]: ...


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class RunLock(ABC):
    """The run lock of one root (see the module docstring). ``rel`` is the root-relative path
    of the lock record this run holds (or last examined); ``took_over_from`` is the stale
    lock this run replaced, if any."""

    def __init__(self, files: LockFiles, run_id: str, stale_after_s: float = 60.0, heartbeat_s: float = 5.0):
        self.files = files
        self.rel = f"{META}/lock.json"
        self.run_id = run_id
        self.stale_after_s = stale_after_s
        self.heartbeat_s = heartbeat_s
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._started = time.time()
        self.took_over_from: LockRecord | None = None
        self.beat_errors = 0  # heartbeats that failed (the store unreachable, ...); the next beat tries again
        self.last_beat_error: str | None = None

    # -- what the two algorithms do differently -------------------------------------
    @abstractmethod
    def _take(self) -> None:
        """Create this run's lock record, taking over a stale one; ``LockHeld`` when a live
        run holds the lock."""

    @abstractmethod
    def _garbage_age(self, text: str) -> float:
        """How old an unparsable lock record is (seconds), to judge whether it is stale."""

    def _is_current(self) -> bool:
        """The record at ``rel`` is the root's lock (not an older generation)."""
        return True

    # -- shared -----------------------------------------------------------------------
    def _record(self, started: float) -> LockRecord:
        return LockRecord(run_id=self.run_id, host=socket.gethostname(), pid=os.getpid(), started=started,
                          heartbeat=time.time())

    def _read(self) -> LockRecord | None:
        return self._parse(self.files.read_text(self.rel))

    def _parse(self, text: str | None) -> LockRecord | None:
        if text is None:
            return None
        try:
            return LockRecord.model_validate_json(text)
        except ValueError:
            # Half-written by a killed owner: treat as stale once old enough.
            return LockRecord(run_id="?", host="?", pid=0, started=0.0, heartbeat=time.time() - self._garbage_age(text))

    def _is_stale(self, rec: LockRecord) -> bool:
        if time.time() - rec.heartbeat > self.stale_after_s:
            return True
        return rec.host == socket.gethostname() and rec.pid != os.getpid() and not _pid_alive(rec.pid)

    def _held(self, rec: LockRecord | None) -> LockHeld:
        return LockHeld(self.files.url, rec, time.time() - rec.heartbeat if rec else 0.0)

    def _create(self) -> bool:
        return self.files.create_json(self.rel, self._record(time.time()).model_dump(mode="json"))

    def acquire(self) -> None:
        self._take()
        self._started = time.time()
        self._thread = threading.Thread(target=self._beat, daemon=True, name="homegrasp-lock-heartbeat")
        self._thread.start()

    def _still_mine(self) -> bool:
        rec = self._read()
        return rec is not None and rec.run_id == self.run_id and self._is_current()

    def _beat(self) -> None:
        while not self._stop.wait(self.heartbeat_s):
            try:
                if not self._still_mine():
                    return  # lost the lock (taken over): stop beating; release() will not delete it
                self.files.write_json(self.rel, self._record(self._started).model_dump(mode="json"))
            except Exception as exc:  # any client error (s3fs lets botocore's connection errors through)
                # recorded, not raised: a dead heartbeat thread would let the lock go stale unseen
                self.beat_errors += 1
                self.last_beat_error = f"{type(exc).__name__}: {exc}"

    def release(self) -> None:
        self._stop.set()
        if self._thread:
            self._thread.join(timeout=2)
        if self._still_mine():
            self.files.delete(self.rel)

    def __enter__(self) -> RunLock:
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()


class FileLock(RunLock):
    """The lock of a local root: ``<root>/_homegrasp/lock.json``, created with ``O_EXCL``."""

    def __init__(self, files: LockFiles, root: Path, run_id: str, stale_after_s: float = 60.0,
                 heartbeat_s: float = 5.0):
        super().__init__(files, run_id, stale_after_s, heartbeat_s)
        self.path = root / self.rel

    def _garbage_age(self, text: str) -> float:
        return time.time() - self.path.stat().st_mtime

    def _take(self) -> None:
        for _ in range(TAKE_TRIES):
            if self._create():
                for stale in self.path.parent.glob("lock.stale.*.json"):
                    stale.unlink(missing_ok=True)
                return
            text = self.files.read_text(self.rel)
            rec = self._parse(text)
            if rec is None or text is None:
                continue  # released meanwhile
            if not self._is_stale(rec):
                raise self._held(rec)
            self._move_aside(text, rec)
        raise self._held(None)

    def _move_aside(self, judged: str, rec: LockRecord) -> None:
        """Rename the lock file judged stale (its text ``judged``) out of the way, under a
        takeover guard (``lock.takeover``, created with ``O_EXCL``) and only if the file still
        holds that text: a contender that judged the same lock stale must not move the fresh
        lock the winner of the takeover created meanwhile. A guard older than
        ``stale_after_s`` was left by a contender that died during its takeover."""
        guard = self.path.with_name("lock.takeover")
        try:
            os.close(os.open(guard, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
        except FileExistsError:
            try:
                if time.time() - guard.stat().st_mtime > self.stale_after_s:
                    guard.unlink(missing_ok=True)
            except FileNotFoundError:
                pass
            time.sleep(GUARD_WAIT_S)  # another contender is taking over: look again
            return
        try:
            if self.files.read_text(self.rel) == judged:
                os.rename(self.path, self.path.with_name(f"lock.stale.{uuid.uuid4().hex[:8]}.json"))
                self.took_over_from = rec
        except FileNotFoundError:
            pass
        finally:
            guard.unlink(missing_ok=True)


class GenerationLock(RunLock):
    """The lock of an object-store root: generations ``_homegrasp/lock/<n>.json``."""

    def _garbage_age(self, text: str) -> float:
        return 0.0 if not text else self.stale_after_s + 1  # object writes are whole: garbage is stale

    def _generations(self) -> list[int]:
        return sorted(int(n) for n in self.files.list_names(f"{META}/lock") if n.isdigit())

    def _is_current(self) -> bool:
        gens = self._generations()
        return bool(gens) and self.rel.endswith(f"/{gens[-1]:012d}.json")

    def _take(self) -> None:
        try:
            self._take_generation()
        except StoreError:
            raise
        except Exception as exc:
            # The lock is a run's first write to an object store: name what is wrong with it.
            raise RootError(f"{self.files.url}: cannot write there ({type(exc).__name__}: {exc}); check the "
                            "bucket, the endpoint (AWS_ENDPOINT_URL) and the credentials") from exc

    def _take_generation(self) -> None:
        for _ in range(10):
            gens = self._generations()
            rec: LockRecord | None = None
            if gens:
                self.rel = f"{META}/lock/{gens[-1]:012d}.json"
                rec = self._read()
                if rec is None:
                    continue  # released meanwhile
                if not self._is_stale(rec):
                    raise self._held(rec)
            self.rel = f"{META}/lock/{(gens[-1] + 1) if gens else 1:012d}.json"
            if not self._create():
                continue  # another contender created this generation first: re-examine
            self.took_over_from = rec
            for g in gens:
                self.files.delete(f"{META}/lock/{g:012d}.json")
            return
        raise self._held(None)
