"""The driver <-> worker messages (``pipeline/payload.py``): frozen records that cross every
process boundary as JSON, and what a worker answers when it cannot even set a unit up."""

from __future__ import annotations

import pydantic
import pytest

from homegrasp.pipeline.payload import UnitPayload, UnitResult
from homegrasp.pipeline.store import open_store
from homegrasp.pipeline.worker import execute_unit_json
from homegrasp.schemas.config import load_config


def _payload(tmp_path, **kw) -> UnitPayload:
    fields = dict(root=str(tmp_path / "root"), stage="toy.numbers", key="u000", fingerprint="f" * 64,
                  config=load_config("tiny").to_json(), registry="homegrasp.registry", plugins=("/x/plugin.py",),
                  cache_dir=str(tmp_path / "cache"), run_id="run-1", max_attempts=2)
    return UnitPayload(**(fields | kw))


def test_the_payload_is_frozen_typed_json(tmp_path):
    p = _payload(tmp_path)
    assert UnitPayload.model_validate_json(p.model_dump_json()) == p
    with pytest.raises(pydantic.ValidationError):
        p.key = "u001"  # frozen
    with pytest.raises(pydantic.ValidationError, match="extra"):
        UnitPayload.model_validate_json(p.model_dump_json()[:-1] + ', "retries": 3}')
    with pytest.raises(pydantic.ValidationError, match="max_attempts"):
        _payload(tmp_path, max_attempts=0)
    with pytest.raises(pydantic.ValidationError, match="status"):
        UnitResult(stage="s", key="k", status="fine")


def test_a_worker_that_cannot_set_a_unit_up_answers_failed_and_records_why(tmp_path):
    p = _payload(tmp_path, registry="homegrasp.no_such_registry")
    res = UnitResult.model_validate_json(execute_unit_json(p.model_dump_json()))
    assert (res.stage, res.key, res.status, res.kind, res.attempts) == ("toy.numbers", "u000", "failed", "error", 1)
    assert res.error.startswith("worker set-up failed: ModuleNotFoundError")
    rec = open_store(p.root).failures("toy.numbers")["u000"]
    assert rec.exception_type == "ModuleNotFoundError" and rec.run_id == "run-1" and rec.fingerprint == p.fingerprint
