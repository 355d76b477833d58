"""The messages between the driver and a worker: what a unit run is handed
(``UnitPayload``) and what it answers (``UnitResult``). Frozen pydantic records, sent as
JSON strings (``model_dump_json`` / ``model_validate_json``) by every executor alike:
in-process, the local pool and Ray, so nothing but JSON crosses a process boundary."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

UnitStatus = Literal["committed", "duplicate", "skipped", "failed", "crashed"]


class UnitPayload(BaseModel):
    """One unit to run, as the driver planned it."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    root: str = Field(description="The dataset root as a worker opens it: an absolute path or a URL "
                      "(Store.shared_url).")
    stage: str
    key: str
    fingerprint: str = Field(description="The unit fingerprint the driver expects (engine docstring).")
    config: str = Field(description="The run's configuration as JSON (HomegraspConfig.to_json); kept as "
                        "text so a worker parses each distinct configuration once.")
    manifest: str = Field("", description="Root-relative path of the stage's input manifest ('' = none).")
    registry: str = Field(description="Module path of the stage registry (StageRegistry.module).")
    plugins: tuple[str, ...] = Field((), description="Absolute paths of --stage-plugin files.")
    cache_dir: str = Field(description="Absolute path of the content-addressed cache.")
    run_id: str
    max_attempts: int = Field(ge=1, description="Attempts of the unit before it is recorded as failed.")
    failed_before: bool = Field(True, description="A failure record of the unit existed when the driver planned "
                                "it (the worker deletes it on commit; False spares an object store a request).")


class UnitResult(BaseModel):
    """What became of one unit: ``status`` "committed" / "duplicate" (another attempt
    committed the same data) / "skipped" (already committed) / "failed" (a failure record was
    written; ``kind`` "rejected" or "error") / "crashed" (the worker process died: the
    executor reports it and the driver writes the failure record)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    stage: str
    key: str
    status: UnitStatus
    kind: Literal["", "rejected", "error", "crashed"] = Field("", description="Of a failed unit: why.")
    error: str = ""
    attempts: int | None = None
    duration_s: float | None = Field(None, description="Seconds of the committed attempt.")
    counters: dict[str, float] | None = None
