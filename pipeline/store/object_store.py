"""A dataset root on object storage: any writable fsspec URL (``s3://bucket/prefix``,
``gs://``, ``memory://`` in tests). No rename exists there, so (package docstring, steps
1-5):

- a unit is written into a private local directory, uploaded under a fresh attempt prefix
  ``<stage>/<key>/<attempt>/``, then its done record is created with a conditional create
  (``pipe_file(mode="create")``; S3: ``If-None-Match: *``) that only one attempt wins;
- attempts no done record names are deleted by ``clean_tmp`` (under the lock);
- readers resolve a unit through its done record, and get local copies verified against
  its digest (``unit_dir``; ``unit_copies`` batch by batch for ``check``), or, where no bytes
  are needed, compare the stage's listing with the objects (bytes, ETag) the record holds
  from the commit (``DoneRecord.objects``; ``unit_copies(read_data=False)``);
- the lock is a ``GenerationLock``; the run log is uploaded whole at every flush.

Endpoints and credentials come from the usual s3fs/botocore configuration
(``AWS_ENDPOINT_URL``, ``AWS_ACCESS_KEY_ID``/``AWS_SECRET_ACCESS_KEY`` or an instance role).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
import uuid
from collections.abc import Iterator, Mapping
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import fsspec

from homegrasp.schemas.config.engine import DEFAULT_WORKER_CACHE_BYTES
from homegrasp.schemas.layout import done_relpath, unit_relpath
from homegrasp.schemas.records import DoneRecord

from ..input_cache import InputCache
from .digest import verify_digest
from .errors import CommitRace, NonDeterministicUnit, NotCommitted, RootError, StoreError, UnitCorrupt
from .lock import GenerationLock, RunLock
from .protocol import CommitStatus, UnitCopy
from .records import RECORD_BATCH, DoneEntry, RecordKeeping, done_payload, json_bytes
from .roots import META, READ_ONLY_PROTOCOLS, check_key, default_cache_dir, is_url, parse_root

INDEX_VERSION = 2  # a stage index entry: [record ETag, fingerprint, digest, duration_s, attempt, objects stamp]
Objects = Mapping[str, tuple[int, str]]  # a unit's objects by path below its attempt prefix: (bytes, ETag)


class _Indexed(NamedTuple):
    """What a stage's index holds of one done record (``done_index``, ``unit_copies``)."""

    fingerprint: str
    digest: str
    duration_s: float
    attempt: str
    stamp: str  # objects_stamp of the record's ``objects`` ("" when it holds none)


def _indexed(rec: DoneRecord) -> _Indexed:
    return _Indexed(rec.fingerprint, rec.digest, rec.duration_s, rec.attempt, objects_stamp(rec.objects))


def _etag(info: dict) -> str:
    """An object's ETag in a listing entry, without the quotes S3 puts around it ("" when the
    backend lists none)."""
    return str(info.get("ETag") or info.get("etag") or "").strip('"')


def objects_stamp(objects: Objects) -> str:
    """sha256 over a unit's objects (path, bytes, ETag), sorted by path, its first 32 hex digits:
    how the stage index holds a record's ``objects``, compared with the same stamp of the
    bucket's listing. "" for none."""
    if not objects:
        return ""
    h = hashlib.sha256()
    for name, (size, etag) in sorted(objects.items()):
        h.update(f"{name}\0{int(size)}\0{etag}\n".encode())
    return h.hexdigest()[:32]


def object_differences(recorded: Objects, listed: Objects) -> list[tuple[str, str]]:
    """(object path, what differs) between a done record's commit-time ``objects`` and the
    objects a listing shows now under the same attempt prefix, sorted by path."""
    out = []
    for name, (size, etag) in sorted(recorded.items()):
        got = listed.get(name)
        if got is None:
            out.append((name, f"object missing ({size} bytes at commit)"))
        elif got[0] != size:
            out.append((name, f"object truncated or rewritten: {got[0]} bytes, {size} at commit"))
        elif got[1] != etag:
            out.append((name, f"object changed since commit: ETag {got[1] or '-'}, {etag} at commit"))
    out += [(name, "object not in the done record (added after the commit)") for name in sorted(set(listed) - set(recorded))]
    return out


@dataclass
class _Pending:
    """One unit of a ``unit_copies`` batch: its record (fetched: ``text``/``rec``; or the index's
    entry: ``indexed``), the attempt and digest it names, the stamp of its commit-time objects,
    the objects the listing shows under that attempt, and whether it is compared by listing."""

    key: str
    text: str | None
    rec: DoneRecord | None
    indexed: bool
    attempt: str = ""
    digest: str = ""
    stamp: str = ""
    files: dict[str, tuple[int, str]] = field(default_factory=dict)
    listed: bool = False

    @property
    def has_record(self) -> bool:
        return self.indexed or self.rec is not None

    @property
    def download(self) -> bool:
        return self.has_record and bool(self.attempt) and bool(self.files) and not self.listed


def _parse_done(text: str | None) -> DoneRecord | None:
    if text is None:
        return None
    try:
        return DoneRecord.model_validate_json(text)
    except ValueError:
        return None


class _UploadedLog:
    """A run log kept in memory and uploaded whole at every ``flush`` (objects cannot be appended)."""

    def __init__(self, store: ObjectStore, rel: str):
        self._store, self._rel = store, rel
        self._lines: list[str] = []

    def write(self, line: str) -> None:
        self._lines.append(line)

    def flush(self) -> None:
        if self._lines:
            self._store.fs.pipe_file(self._store.path(self._rel), "".join(self._lines).encode())

    def close(self) -> None:
        self.flush()


class ObjectStore(RecordKeeping):
    """The bookkeeping of an object-store root ``url`` (normalised by ``parse_root``).

    ``fs`` is its fsspec filesystem, ``protocol`` its scheme; local copies of units go to
    ``cache_dir`` (default: ``default_cache_dir()``)."""

    def __init__(self, url: str, cache_dir: Path | None = None):
        self.url = parse_root(url)
        if not is_url(self.url):
            raise RootError(f"{url}: not an object-store URL")
        self.fs, self._base = fsspec.core.url_to_fs(url)
        self.protocol = url.split("://", 1)[0]
        self._cache_dir = cache_dir
        self._input_cache: InputCache | None = None
        # stage -> (ETags, entries, changed) of the last done_index read (save_done_index)
        self._indexes: dict[str, tuple[dict[str, str], dict[str, _Indexed], bool]] = {}
        self.records_fetched = 0  # done records the last done_index fetched (the rest came from the index)

    @property
    def shared_url(self) -> str:
        return self.url

    def path(self, rel: str) -> str:
        """The root-relative ``rel`` as a path of ``fs`` (no scheme)."""
        return f"{self._base.rstrip('/')}/{rel}" if rel else self._base

    def location(self, rel: str) -> str:
        return f"{self.url}/{rel}"

    # -- metadata files ---------------------------------------------------------------
    def read_text(self, rel: str) -> str | None:
        try:
            return self.fs.cat_file(self.path(rel)).decode()
        except FileNotFoundError:
            return None

    def read_many(self, rels: list[str]) -> dict[str, str]:
        """Fetched concurrently (fsspec ``cat``)."""
        if not rels:
            return {}
        got = self.fs.cat([self.path(r) for r in rels], on_error="omit")
        base = self.path("")
        out = {}
        for path, data in got.items():
            rel = path[len(base):].lstrip("/") if path.startswith(base) else path
            if isinstance(data, bytes):
                out[rel] = data.decode()
        return out

    def write_json(self, rel: str, payload: dict) -> None:
        self.fs.pipe_file(self.path(rel), json_bytes(payload))

    def create_json(self, rel: str, payload: dict) -> bool:
        """Create a root-relative JSON file only if it does not exist; False if it does
        (fsspec ``mode="create"``; S3: ``If-None-Match: *``, atomic on the server, so of two
        concurrent creators exactly one succeeds)."""
        try:
            self.fs.pipe_file(self.path(rel), json_bytes(payload), mode="create")
        except FileExistsError:
            return False
        except NotImplementedError as exc:
            raise RootError(f"{self.url}: the {self.protocol}:// backend cannot write ({exc})") from None
        return True

    def delete(self, rel: str) -> None:
        try:
            self.fs.rm_file(self.path(rel))
        except FileNotFoundError:
            pass
        self.fs.invalidate_cache()

    def _ls(self, rel_dir: str) -> list[str]:
        try:
            entries = self.fs.ls(self.path(rel_dir), detail=False, refresh=True)
        except FileNotFoundError:
            return []
        return [e.rstrip("/").rsplit("/", 1)[-1] for e in entries]

    def list_names(self, rel_dir: str, suffix: str = ".json") -> list[str]:
        return sorted(n[: -len(suffix)] for n in self._ls(rel_dir) if n.endswith(suffix) and not n.startswith("."))

    def done_index(self, stage: str) -> dict[str, DoneEntry]:
        """As for every root, read through the stage's index (``_homegrasp/index/<stage>.json``,
        written by the writer run, ``save_done_index``): one listing of the done records gives
        each record's ETag, and only records whose ETag the index does not hold are fetched. An
        ETag names the object's content (S3: the MD5 of a plain PUT; a rewrite gets a new one), so
        a stale or missing index costs fetches, never a wrong answer. Backends whose listings
        carry no ETag (``memory://``) fetch every record."""
        folder = f"{META}/done/{stage}"
        etags = self._done_etags(stage)
        known = self._read_index(stage)
        out = self._index_hits(etags, known)
        fetch = [k for k in etags if k not in out]
        self.records_fetched = len(fetch)
        for start in range(0, len(fetch), RECORD_BATCH):
            batch = fetch[start:start + RECORD_BATCH]
            texts = self.read_many([f"{folder}/{k}.json" for k in batch])
            for k in batch:
                rec = _parse_done(texts.get(f"{folder}/{k}.json"))
                if rec is not None:
                    out[k] = _indexed(rec)
        self._indexes[stage] = ({k: etags[k] for k in out if etags.get(k)}, out, len(fetch) > 0 or
                                set(known) != set(out))
        return {k: DoneEntry(e.fingerprint, e.digest, e.duration_s) for k, e in sorted(out.items())}

    def _done_etags(self, stage: str) -> dict[str, str]:
        """The ETag of every done record of ``stage`` ("" where the backend lists none), by key:
        one listing."""
        try:
            entries = self.fs.ls(self.path(f"{META}/done/{stage}"), detail=True, refresh=True)
        except FileNotFoundError:
            entries = []
        etags: dict[str, str] = {}
        for e in entries:
            name = e["name"].rstrip("/").rsplit("/", 1)[-1]
            if name.endswith(".json") and not name.startswith(".") and e.get("type") != "directory":
                etags[name[:-5]] = _etag(e)
        return etags

    @staticmethod
    def _index_hits(etags: dict[str, str], known: dict[str, tuple[str, _Indexed]]) -> dict[str, _Indexed]:
        """The index's entries of the records whose listed ETag is the one it was built from."""
        out = {}
        for key, etag in etags.items():
            hit = known.get(key)
            if etag and hit is not None and hit[0] == etag:
                out[key] = hit[1]
        return out

    def _read_index(self, stage: str) -> dict[str, tuple[str, _Indexed]]:
        """(record ETag, entry) by key; {} for a missing, unreadable or older-version index (the
        next writer run rebuilds it from the records)."""
        text = self.read_text(f"{META}/index/{stage}.json")
        if text is None:
            return {}
        try:
            data = json.loads(text)
            if data.get("version") != INDEX_VERSION:
                return {}
            return {k: (str(v[0]), _Indexed(str(v[1]), str(v[2]), float(v[3]), str(v[4]), str(v[5])))
                    for k, v in data["entries"].items() if isinstance(v, list) and len(v) == 6}
        except (ValueError, KeyError, TypeError, AttributeError):
            return {}

    def save_done_index(self, stage: str) -> None:
        """Write the stage's index from its last ``done_index`` read in this process, if that read
        fetched records the index lacked (the writer run, under its lock, after a stage)."""
        etags, entries, changed = self._indexes.get(stage, ({}, {}, False))
        if changed and etags:
            self.write_json(f"{META}/index/{stage}.json", {"version": INDEX_VERSION, "entries": {
                k: [etags[k], *e] for k, e in sorted(entries.items()) if k in etags}})
            self._indexes[stage] = (etags, entries, False)

    def list_folder(self, rel_dir: str) -> list[str]:
        return self._ls(rel_dir)

    def exists(self) -> bool:
        """The root group or any done/failure record is there."""
        return self.fs.exists(self.path("zarr.json")) or bool(self.stages_with_records())

    # -- units --------------------------------------------------------------------------
    def unit_relpath(self, stage: str, key: str, record: DoneRecord | None = None) -> str:
        """The committed unit's attempt prefix relative to the root, resolved through its done
        record (``record``, or read now)."""
        rec = record or self.read_done(stage, key)
        if rec is None or not rec.attempt:
            raise NotCommitted(self.url, stage, key, "has no (readable) done record naming an attempt")
        return unit_relpath(stage, check_key(key), rec.attempt)

    def unit_url(self, stage: str, key: str, record: DoneRecord | None = None) -> str:
        return self.location(self.unit_relpath(stage, key, record))

    def has_unit(self, stage: str, key: str, record: DoneRecord) -> bool:
        if not record.attempt:
            return False
        return self.fs.exists(self.path(unit_relpath(stage, key, record.attempt)))

    def unit_dir(self, stage: str, key: str) -> Path:
        """A local, digest-verified copy of the unit in the host's input cache (downloaded once
        per digest, in use until ``release_inputs``)."""
        rec = self.read_done(stage, key)
        if rec is None:
            raise NotCommitted(self.url, stage, key)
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

    def limit_input_cache(self, limit_bytes: int) -> None:
        self.input_cache.limit_bytes = limit_bytes

    def release_inputs(self) -> None:
        if self._input_cache is not None:
            self._input_cache.release()

    def fetch_unit(self, rec: DoneRecord, dest: Path) -> Path:
        """Download the unit ``rec`` names into the local directory ``dest`` (absent), verified
        against the record's digest (``UnitCorrupt`` otherwise; nothing is left at ``dest``)."""
        tmp = dest.with_name(f".{dest.name}.{uuid.uuid4().hex[:8]}")
        rel = self.unit_relpath(rec.stage, rec.key, rec)
        prefix = self.path(rel)
        files = sorted(self.fs.find(prefix))
        tmp.mkdir(parents=True)
        if files:
            self.fs.get(files, [str(tmp / f[len(prefix):].lstrip("/")) for f in files])
        try:
            verify_digest(tmp, rec.digest, self.location(rel))
        except UnitCorrupt:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        try:
            os.rename(tmp, dest)
        except OSError:  # another reader put the same (content-addressed) copy in place first
            shutil.rmtree(tmp, ignore_errors=True)
        return dest

    def verify_unit(self, stage: str, key: str) -> None:
        """Downloads the unit into a temporary directory (removed afterwards)."""
        rec = self.read_done(stage, key)
        if rec is None:
            raise NotCommitted(self.url, stage, key)
        with tempfile.TemporaryDirectory(prefix="homegrasp-verify-") as tmp:
            self.fetch_unit(rec, Path(tmp) / "unit")

    def new_tmp_dir(self, stage: str, key: str) -> Path:
        """A private local directory (uploaded by ``commit``)."""
        return Path(tempfile.mkdtemp(prefix=f"homegrasp-{stage}-{check_key(key)}."))

    def commit(self, tmp: Path, record: DoneRecord) -> CommitStatus:
        """Upload ``tmp`` under a fresh attempt prefix, then create the done record naming it.

        Of two attempts of one unit only one create succeeds; the loser finds the winner's
        record and deletes its own objects. A record of an older fingerprint is deleted, then
        created anew; an unreadable one is replaced."""
        attempt = uuid.uuid4().hex[:16]
        prefix = self.path(unit_relpath(record.stage, check_key(record.key), attempt))
        files = sorted(p for p in tmp.rglob("*") if p.is_file())
        try:
            if files:
                self.fs.put([str(p) for p in files], [f"{prefix}/{p.relative_to(tmp).as_posix()}" for p in files])
            objects = self._uploaded_objects(prefix, {p.relative_to(tmp).as_posix(): p.stat().st_size for p in files})
        except BaseException:
            self._rm_prefix(prefix)  # best effort: otherwise the next run's GC removes it
            raise
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        mine = record.model_copy(update={"attempt": attempt, "objects": objects})
        done_rel = done_relpath(record.stage, record.key)
        for _ in range(5):
            if self.create_json(done_rel, done_payload(mine)):
                return "committed"
            existing = self.read_done(record.stage, record.key)
            if existing is None:
                if self.read_text(done_rel) is None:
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
                raise NonDeterministicUnit(record.stage, record.key, existing.digest, record.digest)
            return "duplicate"
        raise CommitRace(record.stage, record.key)

    def _uploaded_objects(self, prefix: str, sizes: dict[str, int]) -> dict[str, tuple[int, str]]:
        """The attempt's objects as the server lists them right after the upload (one listing):
        (bytes, ETag) by path below ``prefix``, what the done record keeps (``DoneRecord.objects``)
        so that ``check`` can compare a listing instead of downloading. {} when the backend's
        listings give no ETag (``memory://``: ``check`` downloads such units). ``StoreError`` when
        the listing does not show exactly the uploaded files with their sizes."""
        if not sizes:
            return {}
        self.fs.invalidate_cache(prefix)
        listed = {path[len(prefix):].lstrip("/"): (int(info.get("size") or 0), _etag(info))
                  for path, info in self.fs.find(prefix, detail=True).items()}
        if {n: size for n, (size, _) in listed.items()} != sizes:
            wrong = sorted(n for n in set(sizes) | set(listed) if sizes.get(n) != (listed.get(n) or (None,))[0])
            raise StoreError(f"{prefix}: the upload does not list as written ({', '.join(wrong[:5])}: "
                             f"{[sizes.get(n) for n in wrong[:5]]} bytes written, "
                             f"{[(listed.get(n) or (None,))[0] for n in wrong[:5]]} listed)")
        return listed if all(etag for _, etag in listed.values()) else {}

    def _rm_prefix(self, prefix: str) -> None:
        try:
            self.fs.rm(prefix, recursive=True)
        except FileNotFoundError:
            pass
        self.fs.invalidate_cache()

    def clean_tmp(self, stage: str) -> int:
        """Delete the attempts of ``stage`` that no done record names (killed or losing
        attempts); an unreadable done record keeps every attempt of its unit for ``check``."""
        base = self.path(stage)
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

    def unit_copies(self, stage: str, keys: list[str] | None, window_bytes: int = 64 * 2**20,
                    read_data: bool = True) -> Iterator[UnitCopy]:
        """The units batch by batch: one listing of the stage (every attempt's objects, sizes and
        ETags) and one of its done records (their ETags), the records the stage's index does not
        hold (``done_index``) fetched concurrently (fsspec ``cat``).

        ``read_data`` (the default): the objects of a batch of about ``window_bytes`` are fetched
        concurrently (fsspec ``get``) into a temporary directory, each unit verified against its
        record's digest, the directory removed once the batch is consumed. ``read_data=False``:
        a unit whose record holds its commit-time ``objects`` is compared with the listing
        (``UnitCopy.listed``; no download); the others are downloaded as above.

        A record naming an attempt without objects, or data not matching its digest (or its
        objects), is a ``UnitCopy`` with ``error`` (``object_errors``); an unparsable record one
        with ``path`` None."""
        base = self.path(stage)
        try:
            listing = self.fs.find(base, detail=True)
        except FileNotFoundError:
            listing = {}
        objects: dict[tuple[str, str], dict[str, tuple[int, str]]] = {}
        for path, info in listing.items():
            parts = path[len(base):].lstrip("/").split("/")
            if len(parts) >= 3:  # <key>/<attempt>/<file...>; the stage group's zarr.json is not a unit
                objects.setdefault((parts[0], parts[1]), {})["/".join(parts[2:])] = (int(info.get("size") or 0),
                                                                                      _etag(info))
        del listing
        etags = self._done_etags(stage)
        if keys is None:  # every done record: the listing just made names them
            keys = sorted(etags)
        hits = self._index_hits(etags, self._read_index(stage))
        for start in range(0, len(keys), RECORD_BATCH):
            window = keys[start:start + RECORD_BATCH]
            texts = self.read_many([done_relpath(stage, check_key(k)) for k in window if k not in hits])
            batch: list[_Pending] = []
            size = 0
            for key in window:
                hit = hits.get(key)
                if hit is not None:
                    item = _Pending(key, None, None, True, hit.attempt, hit.digest, hit.stamp)
                else:
                    text = texts.get(done_relpath(stage, key))
                    rec = _parse_done(text)
                    item = _Pending(key, text, rec, False)
                    if rec is not None:
                        item.attempt, item.digest, item.stamp = rec.attempt, rec.digest, objects_stamp(rec.objects)
                item.files = objects.get((key, item.attempt), {}) if item.attempt else {}
                item.listed = not read_data and item.has_record and bool(item.stamp)
                batch.append(item)
                size += sum(n for n, _ in item.files.values()) if item.download else 0
                if size >= window_bytes:
                    yield from self._fetched_batch(stage, batch, size)
                    batch, size = [], 0
            if batch:
                yield from self._fetched_batch(stage, batch, size)

    def _fetched_batch(self, stage: str, batch: list[_Pending], size: int) -> Iterator[UnitCopy]:
        """One batch of ``unit_copies``, in order: the units to download fetched into one
        temporary directory (only when there are any), the listed ones compared."""
        fetch = [it for it in batch if it.download]
        with tempfile.TemporaryDirectory(prefix="homegrasp-units-") if fetch else nullcontext("") as tmp:
            remote, local = [], []
            for it in fetch:
                prefix = self.path(unit_relpath(stage, it.key, it.attempt))
                for name in it.files:
                    remote.append(f"{prefix}/{name}")
                    local.append(str(Path(tmp) / it.key / name))
            for path in {str(Path(p).parent) for p in local}:
                Path(path).mkdir(parents=True, exist_ok=True)
            if remote:
                self.fs.get(remote, local)
            for it in batch:
                if not it.has_record:
                    yield UnitCopy(key=it.key, record_text=it.text, path=None)
                    continue
                url = self.location(unit_relpath(stage, it.key, it.attempt or "-"))
                if not it.attempt or not it.files:
                    yield UnitCopy(key=it.key, record_text=it.text, path=None, url=url, record_indexed=it.indexed,
                                   error=UnitCorrupt(url, "done record without unit data (attempt "
                                                     f"{it.attempt or '-'} missing)"))
                    continue
                if it.listed:
                    problems = () if objects_stamp(it.files) == it.stamp else self._object_errors(stage, it, url)
                    yield UnitCopy(key=it.key, record_text=it.text, path=None, url=url, record_indexed=it.indexed,
                                   listed=True, object_errors=problems)
                    continue
                udir = Path(tmp) / it.key
                try:
                    verify_digest(udir, it.digest, url)
                except UnitCorrupt as exc:
                    yield UnitCopy(key=it.key, record_text=it.text, path=None, url=url, record_indexed=it.indexed,
                                   error=exc)
                    continue
                yield UnitCopy(key=it.key, record_text=it.text, path=udir, verified=True, local_bytes=size, url=url,
                               record_indexed=it.indexed)

    def _object_errors(self, stage: str, it: _Pending, url: str) -> tuple[UnitCorrupt, ...]:
        """One error per object of ``it`` that differs from its done record's ``objects`` (the
        record fetched now if the index stood in for it)."""
        rec = it.rec or self.read_done(stage, it.key)
        if rec is None or rec.attempt != it.attempt:
            return (UnitCorrupt(url, "the done record changed while the unit was checked (check again)"),)
        diffs = object_differences(rec.objects, it.files) if rec.objects else []
        if diffs:
            return tuple(UnitCorrupt(f"{url}/{name}", reason) for name, reason in diffs)
        # The unit matches its record; the index entry that stood in for the record does not.
        return (UnitCorrupt(self.location(f"{META}/index/{stage}.json"), f"entry {it.key} does not match its done "
                            "record (same record ETag, other objects): the index is damaged; the next writer run "
                            "rebuilds it once it is removed"),)

    # -- the writer run -----------------------------------------------------------------
    def check_writable(self, one_process: bool) -> None:
        if self.protocol in READ_ONLY_PROTOCOLS or getattr(self.fs, "read_only", False):
            raise RootError(f"{self.url}: the {self.protocol}:// backend is read-only; a dataset cannot be "
                            "written there")
        if self.protocol == "memory" and not one_process:
            raise RootError(f"{self.url}: a memory:// root lives in one process; run it with --workers 1")

    def lock(self, run_id: str, stale_after_s: float = 60.0, heartbeat_s: float = 5.0) -> RunLock:
        return GenerationLock(self, run_id, stale_after_s, heartbeat_s)

    def open_log(self, rel: str) -> _UploadedLog:
        return _UploadedLog(self, rel)
