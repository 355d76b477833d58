"""The per-host cache of local copies of input units, bounded in bytes, least recently used out.

A unit of an object-store root is read from a local, digest-verified copy
(``Store.unit_dir``). The copies live under ``<HOMEGRASP_CACHE>/units/<stage>/`` and are
shared by every process on the host (pool workers, Ray workers, CLI readers)::

    <stage>/<key>.<digest24>/           one entry: the unit's files (content-addressed)
    <stage>/.<key>.<digest24>.lease     its lease file: the entry's size in bytes (text);
                                        mtime = last use; a shared flock = in use
    <stage>/.<key>.<digest24>.<nonce>/  a download in progress (or an entry being deleted)

Using an entry takes a shared ``flock`` on its lease file and keeps it until the user
releases it (a worker: when its unit ends), so an entry is never evicted while any
process uses it; a process that dies releases its locks with its file descriptors.
Eviction takes the exclusive lock without waiting (an entry in use is skipped), renames
the entry aside and deletes it, least recently used first, until the entries fit in
``limit_bytes``. Entries in use may hold the cache above the limit while they are in use
(a unit needs its inputs on disk); the next trim after their release brings it under.

The limit is ``engine.worker_cache_bytes``; ``homegrasp cache info|prune`` reports and
trims it (and the CoACD cache, ``<HOMEGRASP_CACHE>/coacd``).
"""

from __future__ import annotations

import fcntl
import os
import shutil
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

LEASE_SUFFIX = ".lease"


@dataclass(frozen=True)
class CacheEntry:
    stage: str
    name: str          # <key>.<digest24>
    path: Path
    bytes: int
    last_used: float   # unix seconds
    in_use: bool


def tree_bytes(path: Path) -> int:
    """Bytes of the regular files below ``path`` (0 when it is gone)."""
    total = 0
    for dirpath, _, files in os.walk(path):
        for f in files:
            try:
                total += os.lstat(os.path.join(dirpath, f)).st_size
            except FileNotFoundError:
                continue
    return total


def _lease_path(entry: Path) -> Path:
    return entry.with_name(f".{entry.name}{LEASE_SUFFIX}")


def _open_locked(lease: Path, exclusive: bool, wait: bool) -> int | None:
    """An fd of ``lease`` (created if absent) holding the flock, or None when it is held
    elsewhere (``wait`` False). Retries when the file was replaced while waiting."""
    while True:
        fd = os.open(lease, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, (fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH) | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            os.close(fd)
            return None
        try:
            same = os.fstat(fd).st_ino == os.stat(lease).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd
        os.close(fd)  # an evictor unlinked this lease file while we waited: take the new one


@contextmanager
def host_lock(path: Path) -> Iterator[None]:
    """Hold an exclusive ``flock`` on ``path`` (created if absent) for the block: one process of
    the host at a time does what it guards; the others wait. A process that dies releases it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = _open_locked(path, exclusive=True, wait=True)
    assert fd is not None  # a waiting lock is always taken
    try:
        yield
    finally:
        os.close(fd)


def _read_size(fd: int) -> int | None:
    try:
        return int(os.pread(fd, 32, 0).decode().strip())
    except ValueError:
        return None


def _write_size(fd: int, size: int) -> None:
    data = str(size).encode()
    os.pwrite(fd, data, 0)
    os.ftruncate(fd, len(data))


class InputCache:
    """The cache of local unit copies under ``base`` (``<HOMEGRASP_CACHE>/units``), trimmed to
    ``limit_bytes``. ``lease`` hands out an entry and holds it in use until ``release``."""

    def __init__(self, base: Path, limit_bytes: int):
        self.base = Path(base)
        self.limit_bytes = int(limit_bytes)
        self._leases: dict[Path, int] = {}  # entry -> fd holding its shared lock
        self._fetched_bytes = 0             # downloaded since the last trim

    def entry_path(self, stage: str, key: str, digest: str) -> Path:
        return self.base / stage / f"{key}.{digest[:24]}"

    def lease(self, stage: str, key: str, digest: str, fetch: Callable[[Path], object]) -> Path:
        """The local copy of unit ``stage/key`` with output digest ``digest``, in use until
        ``release``: downloaded with ``fetch(dest)`` (which must create ``dest``, verified)
        when absent; after downloads the entries not in use are trimmed to the limit."""
        entry = self.entry_path(stage, key, digest)
        if entry in self._leases:
            os.utime(self._leases[entry])
            return entry
        entry.parent.mkdir(parents=True, exist_ok=True)
        fd = _open_locked(_lease_path(entry), exclusive=False, wait=True)
        assert fd is not None
        try:
            fetched = not entry.is_dir()
            if fetched:
                fetch(entry)
            size = _read_size(fd)
            if size is None:
                size = tree_bytes(entry)
                _write_size(fd, size)
            os.utime(fd)
        except BaseException:
            os.close(fd)
            raise
        self._leases[entry] = fd
        if fetched:
            # A trim scans every entry: do it after downloads worth an eighth of the limit
            # (so the cache overshoots by at most that much per process while a unit runs).
            self._fetched_bytes += size
            if self._fetched_bytes * 8 >= self.limit_bytes:
                self.trim()
        return entry

    def release(self) -> None:
        """End the use of every entry this object leased; then trim the cache to the limit."""
        leases, self._leases = self._leases, {}
        for fd in leases.values():
            os.close(fd)
        if leases:
            self.trim()

    def entries(self) -> list[CacheEntry]:
        """Every entry of the cache (``in_use``: leased by some process now, this one included)."""
        out: list[CacheEntry] = []
        if not self.base.is_dir():
            return out
        for stage_dir in sorted(p for p in self.base.iterdir() if p.is_dir()):
            for path in sorted(p for p in stage_dir.iterdir() if p.is_dir() and not p.name.startswith(".")):
                lease = _lease_path(path)
                fd = _open_locked(lease, exclusive=True, wait=False)
                in_use = fd is None or path in self._leases
                if fd is not None:
                    size = _read_size(fd)
                    if size is None:
                        size = tree_bytes(path)
                        _write_size(fd, size)
                    last = os.fstat(fd).st_mtime
                    os.close(fd)
                else:
                    size = tree_bytes(path)
                    last = lease.stat().st_mtime if lease.exists() else time.time()
                out.append(CacheEntry(stage=stage_dir.name, name=path.name, path=path, bytes=size, last_used=last,
                                      in_use=in_use))
        return out

    def trim(self, limit_bytes: int | None = None) -> tuple[int, int]:
        """Evict entries not in use, least recently used first, until the cache holds at most
        ``limit_bytes`` (default: this cache's limit); delete abandoned downloads. Returns
        (entries evicted, bytes freed)."""
        limit = self.limit_bytes if limit_bytes is None else int(limit_bytes)
        self._fetched_bytes = 0
        self._remove_abandoned()
        entries = self.entries()
        total = sum(e.bytes for e in entries)
        evicted = freed = 0
        for e in sorted(entries, key=lambda e: (e.last_used, e.stage, e.name)):
            if total <= limit:
                break
            if e.in_use or self._evict(e.path):
                continue
            total -= e.bytes
            evicted += 1
            freed += e.bytes
        return evicted, freed

    def _evict(self, entry: Path) -> bool:
        """Delete ``entry`` unless some process uses it; returns True when it was kept."""
        lease = _lease_path(entry)
        fd = _open_locked(lease, exclusive=True, wait=False)
        if fd is None:
            return True
        try:
            trash = entry.with_name(f".{entry.name}.{uuid.uuid4().hex[:8]}")
            try:
                os.rename(entry, trash)
            except FileNotFoundError:
                pass
            else:
                shutil.rmtree(trash, ignore_errors=True)
            lease.unlink(missing_ok=True)
        finally:
            os.close(fd)
        return False

    def _remove_abandoned(self) -> None:
        """Delete ``.<entry>.<nonce>`` folders (downloads of killed processes, half-deleted
        entries) whose entry is not in use: a download in progress holds the entry's lease."""
        if not self.base.is_dir():
            return
        for stage_dir in (p for p in self.base.iterdir() if p.is_dir()):
            for tmp in (p for p in stage_dir.iterdir() if p.is_dir() and p.name.startswith(".")):
                name = tmp.name[1:].rsplit(".", 1)[0]
                entry = stage_dir / name
                if entry in self._leases:
                    continue
                lease = _lease_path(entry)
                fd = _open_locked(lease, exclusive=True, wait=False)
                if fd is None:
                    continue
                try:
                    shutil.rmtree(tmp, ignore_errors=True)
                    if not entry.exists():
                        lease.unlink(missing_ok=True)
                finally:
                    os.close(fd)


def trim_oldest_files(files: list[Path], limit_bytes: int) -> tuple[int, int]:
    """Delete ``files`` oldest (mtime) first until the rest hold at most ``limit_bytes``;
    returns (files deleted, bytes freed). For caches of whole files written atomically,
    such as the CoACD decompositions (a reader holding one open keeps its data)."""
    sized = []
    for p in files:
        try:
            st = p.stat()
        except FileNotFoundError:
            continue
        sized.append((st.st_mtime, p.name, p, st.st_size))
    total = sum(s[3] for s in sized)
    deleted = freed = 0
    for _, _, path, size in sorted(sized):
        if total <= limit_bytes:
            break
        path.unlink(missing_ok=True)
        total -= size
        deleted += 1
        freed += size
    return deleted, freed
