"""The dataset root: unit directories, commits, done/failure records, lock — on a local
directory or on object storage (any writable fsspec URL: ``s3://bucket/prefix``, ``gs://``,
``memory://`` in tests).

Layout (see also ``homegrasp layout`` and ``schemas/LAYOUT.md``)::

    <root>/zarr.json                      root group; attrs = schemas.records.RootAttrs
    <root>/<stage>/zarr.json              one group per stage
    <root>/<stage>/<key>/                 one committed unit, local root (a Zarr group or plain files)
    <root>/<stage>/<key>/<attempt>/       one unit attempt, object-store root; committed iff its
                                          done record names it (DoneRecord.attempt)
    <root>/<stage>/.tmp/<key>.<nonce>/    private, in-progress attempts, local root (never read)
    <root>/_homegrasp/done/<stage>/<key>.json      DoneRecord
    <root>/_homegrasp/failures/<stage>/<key>.json  FailureRecord
    <root>/_homegrasp/index/<stage>.json  object-store root: per done record its ETag, fingerprint,
                                          digest, duration, attempt and objects' stamp (the writer
                                          run's; a record whose ETag differs is fetched)
    <root>/_homegrasp/manifests/<stage>.<hash>.json  committed inputs handed to a stage's units
    <root>/_homegrasp/logs/<run_id>.jsonl  one JSON-lines log per run (written by its driver only)
    <root>/_homegrasp/lock.json           the single writer run's lock (local root)
    <root>/_homegrasp/lock/<generation>.json  the writer run's lock (object-store root)

A unit is committed iff its done record exists *and* its fingerprint is the one the
current configuration expects; anything without such a record is ignored and redone.
The dataset digest (``homegrasp digest``) hashes (stage, key, fingerprint, digest) of
the done records only, so it is the same on either backend.

Local root: write into ``.tmp``, rename into place, then write the done record
(atomically, via rename), so a reader never sees a partial unit.

Object-store root (``--out s3://bucket/prefix``; no rename exists there):

1. The worker writes the unit into a private local directory (as for a local root),
   computes its digest, then uploads every file under a fresh attempt prefix
   ``<stage>/<key>/<attempt>/`` (16 random hex digits) and lists it once: each object's
   bytes and ETag go into the done record (``DoneRecord.objects``). Nothing names it yet.
2. Last, it creates the done record with a conditional create (fsspec
   ``pipe_file(mode="create")``; S3: ``PUT`` with ``If-None-Match: *``). Of two attempts
   of one unit (a Ray retry of a task whose first run finished on a lost node) only one
   create succeeds; the loser finds the winner's record (same fingerprint and digest:
   "duplicate") and deletes its own objects. Different data for the same fingerprint is
   an error (the stage is not deterministic), never a silent overwrite. A record of an
   older fingerprint (the configuration changed) is deleted, then created anew.
3. Attempts that no done record names (a killed worker, a loser that died before
   cleaning up) are deleted by the next run, at the start and the end of that stage,
   under the lock ("gc" event in the run log). An unreadable done record keeps every
   attempt of its unit for ``homegrasp check`` to report.
4. Readers resolve a unit through its done record (``DoneRecord.attempt``,
   ``schemas.layout.unit_relpath``), never by listing: the loader and the zarr readers
   open the attempt prefix lazily; code that needs local files (stage inputs on a worker,
   ``check``, ``check --deep``) gets a local copy verified against the record's digest.
   ``check`` of a unit whose only check is its digest (a stage without layouts or stage
   checks) compares the stage's listing with ``DoneRecord.objects`` instead (no download).
5. The run log is uploaded whole at the end of every stage (objects cannot be appended).

The lock on an object store is a sequence of generations ``_homegrasp/lock/<n>.json``,
each made by a conditional create; the newest generation holds the lock. The owner
rewrites it every ``engine.heartbeat_s``; a generation whose heartbeat is older than
``engine.lock_stale_after_s`` (or whose owner died on this host) is taken over by
creating generation n+1, which only one contender can do; the winner deletes the older
generations, and the old owner, seeing a newer generation, stops beating and does not
delete the new lock on release.

Endpoints and credentials come from the usual s3fs/botocore configuration
(``AWS_ENDPOINT_URL``, ``AWS_ACCESS_KEY_ID``/``AWS_SECRET_ACCESS_KEY`` or an instance
role); every Ray node needs them. A ``memory://`` root lives in one
process (``--workers 1`` only); a read-only backend (``http://``, ...) is refused.
"""

from __future__ import annotations

from pathlib import Path

from .digest import digest_dir, verify_digest
from .errors import (
    CommitRace,
    InvalidKey,
    LockHeld,
    NonDeterministicUnit,
    NotCommitted,
    RootError,
    StoreError,
    UnitCorrupt,
)
from .local import LocalStore
from .lock import RunLock
from .object_store import ObjectStore
from .protocol import CommitStatus, LogSink, Store, UnitCopy
from .roots import META, READ_ONLY_PROTOCOLS, check_key, default_cache_dir, is_url, parse_root

__all__ = ["META", "READ_ONLY_PROTOCOLS", "CommitRace", "CommitStatus", "InvalidKey", "LocalStore", "LockHeld",
           "LogSink", "NonDeterministicUnit", "NotCommitted", "ObjectStore", "RootError", "RunLock", "Store",
           "StoreError", "UnitCopy", "UnitCorrupt", "check_key", "default_cache_dir", "digest_dir", "is_url", "open_store",
           "parse_root", "verify_digest"]


def open_store(root: str | Path, cache_dir: Path | None = None) -> Store:
    """The backend for the dataset root ``root`` (validated by ``parse_root``): an
    ``ObjectStore`` for a fsspec URL (local copies of its units go to ``cache_dir``), else a
    ``LocalStore``."""
    text = parse_root(root)
    if is_url(text):
        return ObjectStore(text, cache_dir)
    return LocalStore(text)
