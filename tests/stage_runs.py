"""``homegrasp.pipeline.testing``'s stage runs bound to ``homegrasp.registry.REGISTRY`` (the
library never imports the registry; the tests and benchmarks hand it over here)."""

from __future__ import annotations

from functools import partial

from homegrasp.pipeline import testing
from homegrasp.registry import REGISTRY

run_stages_for_test = partial(testing.run_stages_for_test, registry=REGISTRY)
committed_inputs = partial(testing.committed_inputs, registry=REGISTRY)

__all__ = ["committed_inputs", "run_stages_for_test"]
