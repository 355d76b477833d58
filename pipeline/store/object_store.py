"""A dataset root on object storage: any writable fsspec URL (``s3://bucket/prefix``,
``gs://``, ``memory://`` in tests). No rename exists there, so (package docstring, steps
1-5):

- a unit is written into a private local directory, uploaded under a fresh attempt prefix
  ``<stage>/<key>/<attempt>/``, then its done record is created with a conditional create
  (``pipe_file(mode="create")``; S3: ``If-None-Match: *``) that only one attempt wins;
- attempts no done record names are deleted by ``clean_tmp`` (under the lock);
- readers resolve a unit through its done record, and get local copies verified against
  its digest (``unit_dir``; ``unit_copies`` batch by batch for ``check``);
- the lock is a ``GenerationLock``; the run log is uploaded whole at every flush.

Endpoints and credentials come from the usual s3fs/botocore configuration
(``AWS_ENDPOINT_URL``, ``AWS_ACCESS_KEY_ID``/``AWS_SECRET_ACCESS_KEY`` or an instance role).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import uuid
from collections.abc import Iterator
from pathlib import Path

import fsspec

from homegrasp.schemas.config.engine import DEFAULT_WORKER_CACHE_BYTES
from homegrasp.schemas.layout import done_relpath, unit_relpath
from homegrasp.schemas.records import DoneRecord

from ..input_cache import InputCache
from .digest import verify_digest
from .errors import CommitRace, NonDeterministicUnit, NotCommitted, RootError, UnitCorrupt
from .lock import GenerationLock, RunLock
from .protocol import CommitStatus, UnitCopy
from .records import RECORD_BATCH, DoneEntry, RecordKeeping, json_bytes
from .roots import META, READ_ONLY_PROTOCOLS, check_key, default_cache_dir, is_url, parse_root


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
        self._indexes: dict[str, tuple[dict[str, str], dict[str, DoneEntry], bool]] = {}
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
        try:
            entries = self.fs.ls(self.path(folder), detail=True, refresh=True)
        except FileNotFoundError:
            entries = []
        etags: dict[str, str] = {}
        for e in entries:
            name = e["name"].rstrip("/").rsplit("/", 1)[-1]
            if name.endswith(".json") and not name.startswith(".") and e.get("type") != "directory":
                etags[name[:-5]] = str(e.get("ETag") or e.get("etag") or "")
        known = self._read_index(stage)
        out: dict[str, DoneEntry] = {}
        fetch = []
        for key, etag in etags.items():
            hit = known.get(key)
            if etag and hit is not None and hit[0] == etag:
                out[key] = DoneEntry(hit[1], hit[2], float(hit[3]))
            else:
                fetch.append(key)
        self.records_fetched = len(fetch)
        for start in range(0, len(fetch), RECORD_BATCH):
            batch = fetch[start:start + RECORD_BATCH]
            texts = self.read_many([f"{folder}/{k}.json" for k in batch])
            for k in batch:
                rec = _parse_done(texts.get(f"{folder}/{k}.json"))
                if rec is not None:
                    out[k] = DoneEntry(rec.fingerprint, rec.digest, rec.duration_s)
        self._indexes[stage] = ({k: etags[k] for k in out if etags.get(k)}, out, len(fetch) > 0 or
                                set(known) != set(out))
        return dict(sorted(out.items()))

    def _read_index(self, stage: str) -> dict[str, list]:
        text = self.read_text(f"{META}/index/{stage}.json")
        if text is None:
            return {}
        try:
            entries = json.loads(text)["entries"]
            return {k: v for k, v in entries.items() if isinstance(v, list) and len(v) == 4}
        except (ValueError, KeyError, TypeError):
            return {}  # an unreadable index is rebuilt from the records

    def save_done_index(self, stage: str) -> None:
        """Write the stage's index from its last ``done_index`` read in this process, if that read
        fetched records the index lacked (the writer run, under its lock, after a stage)."""
        etags, entries, changed = self._indexes.get(stage, ({}, {}, False))
        if changed and etags:
            self.write_json(f"{META}/index/{stage}.json", {"version": 1, "entries": {
                k: [etags[k], e.fingerprint, e.digest, e.duration_s] for k, e in sorted(entries.items()) if k in etags}})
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

    def unit_copies(self, stage: str, keys: list[str], window_bytes: int = 64 * 2**20) -> Iterator[UnitCopy]:
        """The units fetched batch by batch: one listing of the stage (every attempt's objects
        and sizes), done records and objects fetched concurrently (fsspec ``cat`` / ``get``)
        into a temporary directory per batch of about ``window_bytes``, each unit verified
        against its record's digest, the directory removed once the batch is consumed. A
        record naming an attempt without objects, or data not matching its digest, is a
        ``UnitCopy`` with ``error``; an unparsable record one with ``path`` None."""
        base = self.path(stage)
        try:
            listing = self.fs.find(base, detail=True)
        except FileNotFoundError:
            listing = {}
        objects: dict[tuple[str, str], list[tuple[str, int]]] = {}
        for path, info in listing.items():
            parts = path[len(base):].lstrip("/").split("/")
            if len(parts) >= 3:  # <key>/<attempt>/<file...>; the stage group's zarr.json is not a unit
                objects.setdefault((parts[0], parts[1]), []).append(("/".join(parts[2:]), int(info.get("size") or 0)))
        for start in range(0, len(keys), RECORD_BATCH):
            window = keys[start:start + RECORD_BATCH]
            texts = self.read_many([done_relpath(stage, check_key(k)) for k in window])
            batch: list[tuple[str, str | None, DoneRecord | None, list[tuple[str, int]]]] = []
            size = 0
            for key in window:
                text = texts.get(done_relpath(stage, key))
                rec = _parse_done(text)
                files = objects.get((key, rec.attempt), []) if rec is not None and rec.attempt else []
                batch.append((key, text, rec, files))
                size += sum(n for _, n in files)
                if size >= window_bytes:
                    yield from self._fetched_batch(stage, batch, size)
                    batch, size = [], 0
            if batch:
                yield from self._fetched_batch(stage, batch, size)

    def _fetched_batch(self, stage: str, batch, size: int) -> Iterator[UnitCopy]:
        """One batch of ``unit_copies``: (key, record text, record, [(file, bytes)]) each."""
        with tempfile.TemporaryDirectory(prefix="homegrasp-units-") as tmp:
            remote, local = [], []
            for key, _, rec, files in batch:
                if rec is None or not files:
                    continue
                prefix = self.path(unit_relpath(stage, key, rec.attempt))
                for name, _ in files:
                    remote.append(f"{prefix}/{name}")
                    local.append(str(Path(tmp) / key / name))
            for path in {str(Path(p).parent) for p in local}:
                Path(path).mkdir(parents=True, exist_ok=True)
            if remote:
                self.fs.get(remote, local)
            for key, text, rec, files in batch:
                if rec is None:
                    yield UnitCopy(key=key, record_text=text, path=None)
                    continue
                url = self.location(unit_relpath(stage, key, rec.attempt or "-"))
                if not rec.attempt or not files:
                    yield UnitCopy(key=key, record_text=text, path=None, error=UnitCorrupt(
                        url, f"done record without unit data (attempt {rec.attempt or '-'} missing)"))
                    continue
                udir = Path(tmp) / key
                try:
                    verify_digest(udir, rec.digest, url)
                except UnitCorrupt as exc:
                    yield UnitCopy(key=key, record_text=text, path=None, error=exc)
                    continue
                yield UnitCopy(key=key, record_text=text, path=udir, verified=True, local_bytes=size)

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
