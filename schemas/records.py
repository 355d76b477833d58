"""Engine records written under ``<root>/_homegrasp/``: done records, failure records, lock, log lines."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class _Record(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class DoneRecord(_Record):
    """A committed unit, written last: after its directory was renamed into place (local root)
    or after every object of its attempt was uploaded (object-store root; ``attempt`` names
    that attempt prefix, see ``schemas.layout.unit_relpath``)."""

    stage: str
    key: str
    fingerprint: str = Field(description="sha256 of stage version, config sections, seed, key and input digests.")
    digest: str = Field(description="sha256 over the unit directory's files (relative path, size, content).")
    seed_entropy: list[int]
    counters: dict[str, float] = {}
    attempts: int = 1
    attempt: str = Field("", description="Object-store roots: the attempt prefix holding the unit "
                         "(<stage>/<key>/<attempt>/); empty for a local root (<stage>/<key>/).")
    objects: dict[str, tuple[int, str]] = Field(
        default_factory=dict, description="Object-store roots: every object of the attempt as the server listed it "
        "right after the upload, by path below the attempt prefix: (bytes, ETag). ``check`` compares the bucket's "
        "listing with it instead of downloading the unit; empty for a local root (and left out of its record file).")
    # Provenance, never part of any digest:
    run_id: str = ""
    host: str = ""
    pid: int = 0
    duration_s: float = 0.0


class FailureRecord(_Record):
    """A unit that failed permanently in the run ``run_id``; removed when the unit later commits."""

    stage: str
    key: str
    fingerprint: str
    kind: Literal["rejected", "error", "crashed"]
    exception_type: str
    message: str
    traceback_digest: str = ""
    traceback: str = ""
    attempts: int = 1
    run_id: str = ""


class LockRecord(_Record):
    run_id: str
    host: str
    pid: int
    started: float
    heartbeat: float


class RootAttrs(_Record):
    """Attributes of the root Zarr group."""

    schema_version: str
    software_version: str
    master_seed: int
    config: dict
    dependency_versions: dict[str, str]
    stages: list[str]
