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
   ``<stage>/<key>/<attempt>/`` (16 random hex digits). Nothing names it yet.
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

import hashlib
import json
import os
import shutil
import socket
import tempfile
import threading
import time
import uuid
from pathlib import Path

from homegrasp.schemas.config.engine import DEFAULT_WORKER_CACHE_BYTES
from homegrasp.schemas.layout import META_DIR, done_relpath, unit_relpath
from homegrasp.schemas.records import DoneRecord, FailureRecord, LockRecord

from .input_cache import InputCache

META = META_DIR
_SAFE = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789._-")
# fsspec protocols that can be read but never written (a dataset root there is an error for a writer).
READ_ONLY_PROTOCOLS = {"http", "https", "github", "zip", "tar", "reference", "libarchive", "git", "data",
                       "jlab", "jupyter", "dbfs-ro", "hf-ro"}


class RootError(ValueError):
    """A dataset root that cannot be used as asked (unknown URL scheme, read-only backend, ...)."""


class UnitCorrupt(ValueError):
    """A committed unit's data does not match the digest of its done record."""


def check_key(key: str) -> str:
    if not key or set(key) - _SAFE or key.startswith("."):
        raise ValueError(f"invalid unit key {key!r}: use [A-Za-z0-9._-], not starting with '.'")
    return key


def default_cache_dir() -> Path:
    """Content-addressed cache shared across runs and datasets (CoACD decompositions, local
    copies of object-store units, ...)."""
    env = os.environ.get("HOMEGRASP_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "homegrasp"


def is_url(root: str | Path) -> bool:
    """``root`` names an fsspec URL other than a local file (``s3://b/p``, ``memory://x``)."""
    text = str(root)
    return "://" in text and not text.startswith(("file://", "local://"))


def parse_root(root: str | Path) -> str:
    """Validate a dataset-root argument: a local path or a fsspec URL of an installed backend.

    Returns it normalised (local: as given; URL: without a trailing '/'). A path that looks
    like a URL mangled into a local path (``s3:/bucket``, ``s3:bucket``) is an error rather
    than a local folder named ``s3:``.
    """
    text = str(root)
    if is_url(text):
        import fsspec

        protocol = text.split("://", 1)[0]
        if protocol not in fsspec.available_protocols():
            raise RootError(f"{text}: unknown URL scheme {protocol!r} (fsspec knows: "
                            f"{', '.join(sorted(fsspec.available_protocols())[:12])}, ...)")
        try:
            fsspec.get_filesystem_class(protocol)
        except ImportError as exc:
            raise RootError(f"{text}: the {protocol}:// backend is not installed ({exc})") from None
        if not text.split("://", 1)[1].strip("/"):
            raise RootError(f"{text}: give a bucket (and optional prefix), e.g. {protocol}://bucket/prefix")
        return text.rstrip("/")
    if text.startswith("file://"):
        text = text[len("file://"):]
    first = Path(text).parts[0] if Path(text).parts else ""
    if first.endswith(":") and len(first) > 2:
        raise RootError(f"{root}: looks like a URL missing '//' (write {first}//bucket/prefix), not a local folder")
    return text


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


def _json_bytes(payload: dict) -> bytes:
    return json.dumps(payload, sort_keys=True, indent=1).encode()


class Store:
    """Bookkeeping of one dataset root: a local (or shared-filesystem) directory, or an
    object-store URL (``remote``). Metadata files are addressed by their path relative to
    the root ('/'-separated); the two backends differ only in how they write and commit.

    ``url`` is the root as a string for both (a local path, or the URL) — what zarr opens.
    ``root`` / ``meta`` are local ``Path`` s and exist for a local root only.
    """

    def __init__(self, root: str | Path, cache_dir: Path | None = None):
        text = parse_root(root)
        self.remote = is_url(text)
        self._cache_dir = cache_dir
        self._input_cache: InputCache | None = None
        if self.remote:
            import fsspec

            self.url = text
            self.fs, self._base = fsspec.core.url_to_fs(text)
            self.fs_protocol = text.split("://", 1)[0]
            self._root: Path | None = None
        else:
            self._root = Path(text)
            self.url = str(self._root)

    # -- paths --------------------------------------------------------------------
    @property
    def root(self) -> Path:
        if self._root is None:
            raise RootError(f"{self.url} is an object-store root: it has no local path (use Store.url)")
        return self._root

    @property
    def meta(self) -> Path:
        return self.root / META

    def _remote_path(self, rel: str) -> str:
        return f"{self._base.rstrip('/')}/{rel}" if rel else self._base

    def location(self, rel: str) -> str:
        """The root-relative ``rel`` as a local path or URL (for messages and zarr)."""
        return f"{self.url}/{rel}" if self.remote else str(self.root / rel)

    def done_path(self, stage: str, key: str) -> Path:
        return self.root / done_relpath(stage, check_key(key))

    def failure_path(self, stage: str, key: str) -> Path:
        return self.meta / "failures" / stage / f"{check_key(key)}.json"

    # -- metadata files (both backends) ---------------------------------------------
    def read_text(self, rel: str) -> str | None:
        """The text of a root-relative file, or None when absent."""
        try:
            if self.remote:
                return self.fs.cat_file(self._remote_path(rel)).decode()
            return (self.root / rel).read_text()
        except FileNotFoundError:
            return None

    def write_json(self, rel: str, payload: dict) -> None:
        """Write (or replace) a root-relative JSON file; readers see the old or the new one whole."""
        if self.remote:
            self.fs.pipe_file(self._remote_path(rel), _json_bytes(payload))
        else:
            write_json_atomic(self.root / rel, payload)

    def write_bytes(self, rel: str, data: bytes) -> None:
        if self.remote:
            self.fs.pipe_file(self._remote_path(rel), data)
        else:
            path = self.root / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}")
            tmp.write_bytes(data)
            os.replace(tmp, path)

    def create_json(self, rel: str, payload: dict) -> bool:
        """Create a root-relative JSON file only if it does not exist; False if it does.

        Local: ``O_EXCL``. Object store: fsspec's ``mode="create"`` (S3: ``If-None-Match: *``,
        atomic on the server, so of two concurrent creators exactly one succeeds).
        """
        data = _json_bytes(payload)
        if self.remote:
            try:
                self.fs.pipe_file(self._remote_path(rel), data, mode="create")
            except FileExistsError:
                return False
            except NotImplementedError as exc:
                raise RootError(f"{self.url}: the {self.fs_protocol}:// backend cannot write ({exc})") from None
            return True
        path = self.root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            return False
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        return True

    def delete(self, rel: str) -> None:
        """Delete a root-relative file if present."""
        if self.remote:
            try:
                self.fs.rm_file(self._remote_path(rel))
            except FileNotFoundError:
                pass
            self.fs.invalidate_cache()
        else:
            (self.root / rel).unlink(missing_ok=True)

    def list_names(self, rel_dir: str, suffix: str = ".json") -> list[str]:
        """Sorted file names (without ``suffix``) directly in a root-relative folder."""
        if self.remote:
            path = self._remote_path(rel_dir)
            try:
                entries = self.fs.ls(path, detail=False, refresh=True)
            except FileNotFoundError:
                return []
            names = [e.rstrip("/").rsplit("/", 1)[-1] for e in entries]
        else:
            folder = self.root / rel_dir
            names = [p.name for p in folder.iterdir() if p.is_file()] if folder.is_dir() else []
        return sorted(n[: -len(suffix)] for n in names if n.endswith(suffix) and not n.startswith("."))

    def read_many(self, rels: list[str]) -> dict[str, str]:
        """Texts of many root-relative files (absent ones left out); concurrent on object stores."""
        if not self.remote:
            return {r: t for r in rels if (t := self.read_text(r)) is not None}
        if not rels:
            return {}
        got = self.fs.cat([self._remote_path(r) for r in rels], on_error="omit")
        base = self._remote_path("")
        out = {}
        for path, data in got.items():
            rel = path[len(base):].lstrip("/") if path.startswith(base) else path
            if isinstance(data, bytes):
                out[rel] = data.decode()
        return out

    def stages_with_records(self) -> list[str]:
        """Stages that have done or failure records."""
        out = set()
        for kind in ("done", "failures"):
            if self.remote:
                try:
                    out |= {e.rstrip("/").rsplit("/", 1)[-1]
                            for e in self.fs.ls(self._remote_path(f"{META}/{kind}"), detail=False, refresh=True)}
                except FileNotFoundError:
                    pass
            elif (self.meta / kind).is_dir():
                out |= {p.name for p in (self.meta / kind).iterdir() if p.is_dir()}
        return sorted(out)

    def exists(self) -> bool:
        """The root holds homegrasp bookkeeping (a ``_homegrasp`` folder or a root group)."""
        if self.remote:
            return self.fs.exists(self._remote_path("zarr.json")) or bool(self.stages_with_records())
        return self.meta.is_dir()

    # -- records ------------------------------------------------------------------
    def read_done(self, stage: str, key: str) -> DoneRecord | None:
        text = self.read_text(done_relpath(stage, check_key(key)))
        if text is None:
            return None
        try:
            return DoneRecord.model_validate_json(text)
        except ValueError:
            return None  # a corrupted record counts as not done; the checker reports it

    def done_records(self, stage: str) -> dict[str, DoneRecord]:
        keys = self.list_names(f"{META}/done/{stage}")
        texts = self.read_many([done_relpath(stage, k) for k in keys])
        out: dict[str, DoneRecord] = {}
        for k in keys:
            text = texts.get(done_relpath(stage, k))
            if text is None:
                continue
            try:
                out[k] = DoneRecord.model_validate_json(text)
            except ValueError:
                continue
        return out

    def committed_keys(self, stage: str, expected: dict[str, str] | None = None) -> list[str]:
        """Keys with a done record (and, if ``expected`` is given, the expected fingerprint)."""
        recs = self.done_records(stage)
        if expected is None:
            return sorted(recs)
        return sorted(k for k, r in recs.items() if expected.get(k) == r.fingerprint)

    def write_failure(self, rec: FailureRecord) -> None:
        self.write_json(f"{META}/failures/{rec.stage}/{check_key(rec.key)}.json", rec.model_dump(mode="json"))

    def clear_failure(self, stage: str, key: str) -> None:
        self.delete(f"{META}/failures/{stage}/{check_key(key)}.json")

    def failures(self, stage: str) -> dict[str, FailureRecord]:
        folder = f"{META}/failures/{stage}"
        keys = self.list_names(folder)
        texts = self.read_many([f"{folder}/{k}.json" for k in keys])
        out: dict[str, FailureRecord] = {}
        for k in keys:
            try:
                out[k] = FailureRecord.model_validate_json(texts[f"{folder}/{k}.json"])
            except (ValueError, KeyError):
                continue
        return out

    # -- units --------------------------------------------------------------------
    def unit_relpath(self, stage: str, key: str, record: DoneRecord | None = None) -> str:
        """The committed unit's path relative to the root, resolved through its done record."""
        if not self.remote:
            return unit_relpath(stage, check_key(key))
        rec = record or self.read_done(stage, key)
        if rec is None or not rec.attempt:
            raise FileNotFoundError(f"{self.url}: {stage}/{key} has no (readable) done record naming an attempt")
        return unit_relpath(stage, check_key(key), rec.attempt)

    def unit_url(self, stage: str, key: str, record: DoneRecord | None = None) -> str:
        """Where zarr (or fsspec) reads the committed unit: a local path or a URL."""
        return self.location(self.unit_relpath(stage, key, record))

    def has_unit(self, stage: str, key: str, record: DoneRecord) -> bool:
        """The unit ``record`` describes is present (its data, not only its record)."""
        if not self.remote:
            return self.unit_dir(stage, key).exists()
        if not record.attempt:
            return False
        return self.fs.exists(self._remote_path(unit_relpath(stage, key, record.attempt)))

    def unit_dir(self, stage: str, key: str) -> Path:
        """A local directory holding the committed unit: the unit itself (local root), or a
        local, digest-verified copy of it in the host's input cache (object-store root;
        downloaded once per digest, in use until ``release_inputs``). Raises ``UnitCorrupt``
        when the downloaded data does not match its record."""
        if not self.remote:
            return self.root / stage / check_key(key)
        rec = self.read_done(stage, key)
        if rec is None:
            raise FileNotFoundError(f"{self.url}: {stage}/{key} is not committed (no readable done record)")
        return self.input_cache.lease(stage, check_key(key), rec.digest, lambda dest: self.fetch_unit(rec, dest))

    @property
    def input_cache(self) -> InputCache:
        """The host's cache of local unit copies (``pipeline.input_cache``): entries handed out by
        ``unit_dir`` stay in use until ``release_inputs``. Its limit defaults to
        ``engine.worker_cache_bytes``' default; a worker sets the configured one."""
        if self._input_cache is None:
            self._input_cache = InputCache((self._cache_dir or default_cache_dir()) / "units",
                                           DEFAULT_WORKER_CACHE_BYTES)
        return self._input_cache

    def release_inputs(self) -> None:
        """End the use of the local unit copies ``unit_dir`` handed out, and trim the cache."""
        if self._input_cache is not None:
            self._input_cache.release()

    def fetch_unit(self, rec: DoneRecord, dest: Path) -> Path:
        """Download the unit ``rec`` names into the local directory ``dest`` (absent), verified
        against the record's digest (``UnitCorrupt`` otherwise; nothing is left at ``dest``)."""
        tmp = dest.with_name(f".{dest.name}.{uuid.uuid4().hex[:8]}")
        prefix = self._remote_path(self.unit_relpath(rec.stage, rec.key, rec))
        files = sorted(self.fs.find(prefix))
        tmp.mkdir(parents=True)
        if files:
            self.fs.get(files, [str(tmp / f[len(prefix):].lstrip("/")) for f in files])
        actual = digest_dir(tmp)
        if actual != rec.digest:
            shutil.rmtree(tmp, ignore_errors=True)
            raise UnitCorrupt(f"{self.url}/{unit_relpath(rec.stage, rec.key, rec.attempt)}: digest mismatch: "
                              f"record {rec.digest[:16]}…, data {actual[:16]}…")
        try:
            os.rename(tmp, dest)
        except OSError:  # another reader put the same (content-addressed) copy in place first
            shutil.rmtree(tmp, ignore_errors=True)
        return dest

    def new_tmp_dir(self, stage: str, key: str) -> Path:
        """A private, empty local directory for one attempt of a unit."""
        if self.remote:
            return Path(tempfile.mkdtemp(prefix=f"homegrasp-{stage}-{check_key(key)}."))
        path = self.root / stage / ".tmp" / f"{check_key(key)}.{uuid.uuid4().hex[:12]}"
        path.mkdir(parents=True)
        return path

    # -- commit -------------------------------------------------------------------
    def commit(self, tmp: Path, record: DoneRecord) -> str:
        """Make the attempt in ``tmp`` the unit and write its done record (last).

        Returns "committed", or "duplicate" when an identical unit (same fingerprint
        and digest) was already committed by another attempt (e.g. a Ray retry of a
        task whose first run finished on a lost node).
        """
        if self.remote:
            return self._commit_remote(tmp, record)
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

    def _commit_remote(self, tmp: Path, record: DoneRecord) -> str:
        attempt = uuid.uuid4().hex[:16]
        rel = unit_relpath(record.stage, check_key(record.key), attempt)
        prefix = self._remote_path(rel)
        files = sorted(p for p in tmp.rglob("*") if p.is_file())
        try:
            if files:
                self.fs.put([str(p) for p in files], [f"{prefix}/{p.relative_to(tmp).as_posix()}" for p in files])
        except BaseException:
            self._rm_prefix(prefix)  # best effort: otherwise the next run's GC removes it
            raise
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        mine = record.model_copy(update={"attempt": attempt})
        done_rel = done_relpath(record.stage, record.key)
        for _ in range(5):
            if self.create_json(done_rel, mine.model_dump(mode="json")):
                return "committed"
            existing = self.read_done(record.stage, record.key)
            if existing is None:
                text = self.read_text(done_rel)
                if text is None:
                    continue  # deleted meanwhile: try to create again
                # Unreadable (corrupt) record: it does not count as committed; replace it.
                self.delete(done_rel)
                continue
            if existing.fingerprint != record.fingerprint:
                # Committed for an older configuration: it stops counting; our record replaces it
                # (its attempt is garbage-collected by the next run).
                self.delete(done_rel)
                continue
            # Same unit committed by another attempt: that attempt won.
            self._rm_prefix(prefix)
            if existing.digest != record.digest:
                raise RuntimeError(f"{record.stage}/{record.key}: two attempts produced different data "
                                   f"({existing.digest[:16]}… committed, {record.digest[:16]}… now): the stage "
                                   "is not deterministic")
            return "duplicate"
        raise RuntimeError(f"could not commit {record.stage}/{record.key}: concurrent writers keep racing")

    def _rm_prefix(self, prefix: str) -> None:
        try:
            self.fs.rm(prefix, recursive=True)
        except FileNotFoundError:
            pass
        self.fs.invalidate_cache()

    def clean_tmp(self, stage: str) -> int:
        """Delete the attempts of ``stage`` that no done record names (killed or losing
        attempts); returns how many attempts were removed. Call only while holding the lock
        and with no unit of ``stage`` in flight."""
        if not self.remote:
            shutil.rmtree(self.root / stage / ".tmp", ignore_errors=True)
            return 0
        base = self._remote_path(stage)
        try:
            files = self.fs.find(base)
        except FileNotFoundError:
            return 0
        self.fs.invalidate_cache()
        keys_with_records = set(self.list_names(f"{META}/done/{stage}"))
        records = self.done_records(stage)
        doomed: set[tuple[str, str]] = set()
        for f in files:
            parts = f[len(base):].lstrip("/").split("/")
            if len(parts) < 3:
                continue  # the stage group's zarr.json
            key, attempt = parts[0], parts[1]
            if key in keys_with_records and key not in records:
                continue  # unreadable record: keep everything of that unit for the checker to report
            if key in records and records[key].attempt == attempt:
                continue
            doomed.add((key, attempt))
        for key, attempt in sorted(doomed):
            self._rm_prefix(f"{base}/{key}/{attempt}")
        return len(doomed)

    # -- digest -------------------------------------------------------------------
    def dataset_digest(self, stages: list[str] | None = None) -> tuple[str, int]:
        """Content digest over all done records (stage, key, output digest), sorted.

        Independent of timing, host names, worker count and backend (local or object
        store). Returns (digest, units).
        """
        h = hashlib.sha256()
        n = 0
        names = stages if stages is not None else self.done_stages()
        for stage in sorted(names):
            for key, rec in sorted(self.done_records(stage).items()):
                h.update(f"{stage}\0{key}\0{rec.fingerprint}\0{rec.digest}\n".encode())
                n += 1
        return h.hexdigest(), n

    def done_stages(self) -> list[str]:
        if self.remote:
            try:
                return sorted(e.rstrip("/").rsplit("/", 1)[-1]
                              for e in self.fs.ls(self._remote_path(f"{META}/done"), detail=False, refresh=True))
            except FileNotFoundError:
                return []
        done_root = self.meta / "done"
        return sorted(p.name for p in done_root.iterdir()) if done_root.is_dir() else []

    def mirror(self, dest: Path, stages: list[str]) -> list[tuple[str, str]]:
        """Make ``dest`` a local dataset root holding the root group, the stage groups, and the
        done records and committed units of ``stages`` (downloaded, digest-verified), for tools
        that need a local root (``check``, ``check --deep``). Unparsable done records are copied
        as they are (the checker reports them). Returns the units that could not be mirrored as
        (URL, reason): data missing or not matching its digest."""
        dest.mkdir(parents=True, exist_ok=True)
        for rel in ["zarr.json", *[f"{s}/zarr.json" for s in stages]]:
            text = self.read_text(rel)
            if text is not None:
                (dest / rel).parent.mkdir(parents=True, exist_ok=True)
                (dest / rel).write_text(text)
        bad: list[tuple[str, str]] = []
        for stage in stages:
            keys = self.list_names(f"{META}/done/{stage}")
            texts = self.read_many([done_relpath(stage, k) for k in keys])
            for key in keys:
                text = texts.get(done_relpath(stage, key), "")
                target = dest / done_relpath(stage, key)
                target.parent.mkdir(parents=True, exist_ok=True)
                try:
                    rec = DoneRecord.model_validate_json(text)
                except ValueError:
                    target.write_text(text)
                    continue
                if not self.has_unit(stage, key, rec):
                    bad.append((self.location(unit_relpath(stage, key, rec.attempt)),
                                f"done record without unit data (attempt {rec.attempt or '-'} missing)"))
                    continue
                try:
                    self.fetch_unit(rec, dest / unit_relpath(stage, key))
                except UnitCorrupt as exc:
                    bad.append(tuple(str(exc).split(": ", 1)))  # type: ignore[arg-type]
                    continue
                write_json_atomic(target, rec.model_copy(update={"attempt": ""}).model_dump(mode="json"))
        return bad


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
    """One writer run per root: a lock record with owner and heartbeat.

    A lock is stale when its heartbeat is older than ``stale_after_s`` or when its
    owner ran on this host and is dead.

    Local root: an ``O_EXCL`` lock file; takeover renames the stale file away first
    (only one contender's rename can succeed), then creates a fresh lock.

    Object-store root (no rename): locks are generations ``_homegrasp/lock/<n>.json``,
    each created with a conditional create. The newest generation is the lock; taking
    over a stale generation n means creating n+1, which only one contender can do; the
    winner then deletes the older generations. The owner rewrites its own generation as
    the heartbeat and deletes it on release.
    """

    def __init__(self, store: Store, run_id: str, stale_after_s: float = 60.0, heartbeat_s: float = 5.0):
        self.store = store
        self.rel = f"{META}/lock.json"
        self.run_id = run_id
        self.stale_after_s = stale_after_s
        self.heartbeat_s = heartbeat_s
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._started = time.time()
        self.took_over_from: LockRecord | None = None

    @property
    def path(self) -> Path:
        return self.store.root / self.rel

    def _record(self, started: float) -> LockRecord:
        return LockRecord(run_id=self.run_id, host=socket.gethostname(), pid=os.getpid(), started=started,
                          heartbeat=time.time())

    def _read(self) -> LockRecord | None:
        text = self.store.read_text(self.rel)
        if text is None:
            return None
        try:
            return LockRecord.model_validate_json(text)
        except ValueError:
            # Half-written by a killed owner: treat as stale once old enough.
            if self.store.remote:
                age = 0.0 if not text else self.stale_after_s + 1  # object writes are whole: garbage is stale
            else:
                age = time.time() - self.path.stat().st_mtime
            return LockRecord(run_id="?", host="?", pid=0, started=0.0, heartbeat=time.time() - age)

    def _is_stale(self, rec: LockRecord) -> bool:
        if time.time() - rec.heartbeat > self.stale_after_s:
            return True
        return rec.host == socket.gethostname() and rec.pid != os.getpid() and not _pid_alive(rec.pid)

    def _held(self, rec: LockRecord) -> LockHeld:
        return LockHeld(f"root {self.store.url} is locked by run {rec.run_id} (pid {rec.pid} on {rec.host}, "
                        f"heartbeat {time.time() - rec.heartbeat:.0f} s ago)")

    def acquire(self) -> None:
        if self.store.remote:
            self._acquire_generation()
        else:
            self._acquire_file()
        self._started = time.time()
        self._thread = threading.Thread(target=self._beat, daemon=True, name="homegrasp-lock-heartbeat")
        self._thread.start()

    def _acquire_file(self) -> None:
        for _ in range(10):
            if not self.store.create_json(self.rel, self._record(time.time()).model_dump(mode="json")):
                rec = self._read()
                if rec is None:
                    continue
                if not self._is_stale(rec):
                    raise self._held(rec) from None
                try:
                    os.rename(self.path, self.path.with_name(f"lock.stale.{uuid.uuid4().hex[:8]}.json"))
                    self.took_over_from = rec
                except FileNotFoundError:
                    pass
                continue
            for stale in self.path.parent.glob("lock.stale.*.json"):
                stale.unlink(missing_ok=True)
            return
        raise LockHeld("could not acquire the lock: contenders keep racing")

    def _generations(self) -> list[int]:
        return sorted(int(n) for n in self.store.list_names(f"{META}/lock") if n.isdigit())

    def _acquire_generation(self) -> None:
        for _ in range(10):
            gens = self._generations()
            if gens:
                self.rel = f"{META}/lock/{gens[-1]:012d}.json"
                rec = self._read()
                if rec is None:
                    continue  # released meanwhile
                if not self._is_stale(rec):
                    raise self._held(rec) from None
            nxt = (gens[-1] + 1) if gens else 1
            self.rel = f"{META}/lock/{nxt:012d}.json"
            if not self.store.create_json(self.rel, self._record(time.time()).model_dump(mode="json")):
                continue  # another contender created this generation first: re-examine
            if gens:
                self.took_over_from = rec
            for g in gens:
                self.store.delete(f"{META}/lock/{g:012d}.json")
            return
        raise LockHeld("could not acquire the lock: contenders keep racing")

    def _still_mine(self) -> bool:
        rec = self._read()
        if rec is None or rec.run_id != self.run_id:
            return False
        if self.store.remote:
            gens = self._generations()
            return bool(gens) and self.rel.endswith(f"/{gens[-1]:012d}.json")
        return True

    def _beat(self) -> None:
        while not self._stop.wait(self.heartbeat_s):
            try:
                if not self._still_mine():
                    return  # lost the lock (taken over): stop beating; release() will not delete it
                self.store.write_json(self.rel, self._record(self._started).model_dump(mode="json"))
            except OSError:
                continue  # a transient store error: the next beat tries again

    def release(self) -> None:
        self._stop.set()
        if self._thread:
            self._thread.join(timeout=2)
        if self._still_mine():
            self.store.delete(self.rel)

    def __enter__(self) -> RunLock:
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()
