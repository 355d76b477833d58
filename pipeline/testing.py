"""Helpers for tests: run stages in-process through the real engine, with ``homegrasp.registry``.

Like the CLI entry point, this module hands the registry to the engine (``pipeline``'s
other modules never import it)."""

from __future__ import annotations

from pathlib import Path

from homegrasp.registry import REGISTRY
from homegrasp.schemas.config import HomegraspConfig

from .engine import Planner, RunReport, run_pipeline
from .inputs import StageInputs
from .store import Store


def run_stages_for_test(root: str | Path, config: HomegraspConfig, stages: list[str] | None = None,
                        workers: int = 1, plugins: tuple[str, ...] = (), cache_dir: Path | None = None) -> RunReport:
    """Run ``stages`` (default: all, with their inputs already committed) on ``root``, in-process."""
    cache = Path(cache_dir) if cache_dir else Path(root).parent / ".homegrasp-cache"
    return run_pipeline(config, root, REGISTRY, stages=stages, executor="local", workers=workers, plugins=plugins,
                        cache_dir=cache, show_progress=False, echo=lambda s: None)


def committed_inputs(root: str | Path, config: HomegraspConfig, stage: str) -> StageInputs:
    """The read-only inputs a unit of ``stage`` would be handed on ``root`` for ``config``:
    the committed upstream units matching the configuration (the engine's own plan)."""
    store = Store(root)
    plan = Planner(config, store, REGISTRY).plan(stage)
    return StageInputs(store, plan.stage.inputs, plan.manifest)
