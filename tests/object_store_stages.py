"""A test double of ``scenes.simulate`` for object-store tests (``--stage-plugin``): writes
the hand-built scene shard of ``shard_fixtures`` (real SHARD_LAYOUT, image stacks zarr-3
sharded) through ``pipeline.io.shards.write_shard``, without physics or inputs."""

from __future__ import annotations

import sys
from pathlib import Path

from homegrasp.pipeline.io.shards import write_shard
from homegrasp.pipeline.stage import Stage, UnitContext

# Loaded by file path in worker processes too, where tests/ is not on sys.path.
sys.path.insert(0, str(Path(__file__).resolve().parent))
from shard_fixtures import shard_arrays


def _shard(ctx: UnitContext) -> None:
    arrays, attrs = shard_arrays(ctx.rng)
    write_shard(ctx.out_dir, arrays, attrs.model_copy(update={"unit_key": ctx.key}), ctx.config.store)


STAGES = (
    Stage(name="scenes.simulate", inputs=(), config_sections=("store",), version="toy-1",
          list_units=lambda c: ["train-00000", "train-00001"], run_unit=_shard),
)
