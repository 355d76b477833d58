"""What both backends share: done and failure records, listings and the dataset digest,
built on each backend's metadata-file primitives (``RecordKeeping``)."""

from __future__ import annotations

import hashlib
import json
from abc import ABC, abstractmethod
from collections.abc import Iterator
from typing import NamedTuple, TypeVar

from pydantic import BaseModel

from homegrasp.schemas.layout import done_relpath
from homegrasp.schemas.records import DoneRecord, FailureRecord

from .roots import META, check_key

R = TypeVar("R", bound=BaseModel)
RECORD_BATCH = 1000  # record files read at once (object store: fetched concurrently)


class DoneEntry(NamedTuple):
    """A done record as the driver plans with it (``RecordKeeping.done_index``)."""

    fingerprint: str
    digest: str
    duration_s: float


def json_bytes(payload: dict) -> bytes:
    """A metadata file's bytes: sorted keys, one-space indent."""
    return json.dumps(payload, sort_keys=True, indent=1).encode()


def done_payload(record: DoneRecord) -> dict:
    """A done record's file payload: ``objects`` only where a commit recorded them (an object
    store), so a local root's record files read as they always did."""
    return record.model_dump(mode="json", exclude={"objects"} if not record.objects else None)


def failure_relpath(stage: str, key: str) -> str:
    """The failure record of a unit, relative to the dataset root."""
    return f"{META}/failures/{stage}/{key}.json"


class RecordKeeping(ABC):
    """Records and listings over the primitives a backend implements: ``read_text``,
    ``read_many``, ``write_json``, ``delete``, ``list_names``, ``list_folder``."""

    @abstractmethod
    def read_text(self, rel: str) -> str | None:
        """The text of a root-relative file, or None when absent."""

    @abstractmethod
    def read_many(self, rels: list[str]) -> dict[str, str]:
        """Texts of many root-relative files (absent ones left out)."""

    @abstractmethod
    def write_json(self, rel: str, payload: dict) -> None:
        """Write (or replace) a root-relative JSON file; readers see the old or the new one whole."""

    @abstractmethod
    def delete(self, rel: str) -> None:
        """Delete a root-relative file if present."""

    @abstractmethod
    def list_names(self, rel_dir: str, suffix: str = ".json") -> list[str]:
        """Sorted file names (without ``suffix``) directly in a root-relative folder."""

    @abstractmethod
    def list_folder(self, rel_dir: str) -> list[str]:
        """Names of the entries (sub-folders) directly in a root-relative folder; [] when absent."""

    def done_stages(self) -> list[str]:
        return sorted(self.list_folder(f"{META}/done"))

    def stages_with_records(self) -> list[str]:
        return sorted(set(self.list_folder(f"{META}/done")) | set(self.list_folder(f"{META}/failures")))

    def read_done(self, stage: str, key: str) -> DoneRecord | None:
        text = self.read_text(done_relpath(stage, check_key(key)))
        if text is None:
            return None
        try:
            return DoneRecord.model_validate_json(text)
        except ValueError:
            return None  # a corrupted record counts as not done; the checker reports it

    def _iter_records(self, folder: str, model: type[R]) -> Iterator[tuple[str, R]]:
        """(key, record) of the readable ``model`` records ``<folder>/<key>.json``, sorted by key
        (unreadable ones left out), read ``RECORD_BATCH`` at a time: only one batch of texts is
        held at once, whatever the number of units."""
        keys = self.list_names(folder)
        for start in range(0, len(keys), RECORD_BATCH):
            batch = keys[start:start + RECORD_BATCH]
            texts = self.read_many([f"{folder}/{k}.json" for k in batch])
            for k in batch:
                text = texts.get(f"{folder}/{k}.json")
                if text is None:
                    continue
                try:
                    yield k, model.model_validate_json(text)
                except ValueError:
                    continue

    def _records(self, folder: str, model: type[R]) -> dict[str, R]:
        """The readable ``model`` records ``<folder>/<key>.json``, by key (unreadable ones left out)."""
        return dict(self._iter_records(folder, model))

    def done_records(self, stage: str) -> dict[str, DoneRecord]:
        return self._records(f"{META}/done/{stage}", DoneRecord)

    def done_index(self, stage: str) -> dict[str, DoneEntry]:
        """What the driver needs of every readable done record of ``stage``, by key: its
        fingerprint, digest and duration (``DoneEntry``; a few hundred bytes per unit where a
        ``DoneRecord`` holds kilobytes: the planner's, status' and digest's view of 100,000 units)."""
        return {k: DoneEntry(r.fingerprint, r.digest, r.duration_s)
                for k, r in self._iter_records(f"{META}/done/{stage}", DoneRecord)}

    def committed_keys(self, stage: str, expected: dict[str, str] | None = None) -> list[str]:
        index = self.done_index(stage)
        if expected is None:
            return sorted(index)
        return sorted(k for k, e in index.items() if expected.get(k) == e.fingerprint)

    def write_failure(self, rec: FailureRecord) -> None:
        self.write_json(failure_relpath(rec.stage, check_key(rec.key)), rec.model_dump(mode="json"))

    def clear_failure(self, stage: str, key: str) -> None:
        self.delete(failure_relpath(stage, check_key(key)))

    def failures(self, stage: str) -> dict[str, FailureRecord]:
        return self._records(f"{META}/failures/{stage}", FailureRecord)

    def dataset_digest(self, stages: list[str] | None = None) -> tuple[str, int]:
        """Content digest over all done records (stage, key, fingerprint, output digest),
        sorted: independent of timing, host names, worker count and backend. Returns
        (digest, units)."""
        h = hashlib.sha256()
        n = 0
        names = stages if stages is not None else self.done_stages()
        for stage in sorted(names):
            for key, rec in sorted(self.done_index(stage).items()):
                h.update(f"{stage}\0{key}\0{rec.fingerprint}\0{rec.digest}\n".encode())
                n += 1
        return h.hexdigest(), n
