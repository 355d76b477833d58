"""Small stages for engine tests, loaded as a plugin file (``--stage-plugin``).

They exercise the engine without physics: ``toy.numbers`` draws arrays from the
unit generator, ``toy.sums`` reads them (one input unit per unit), ``toy.total``
reads all of them. Environment knobs make units slow or failing on purpose.
"""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import numpy as np

from homegrasp.pipeline.io.zarr_groups import write_group
from homegrasp.pipeline.stage import Stage, UnitContext, UnitRejected
from homegrasp.schemas.layout import ArraySpec, GroupSpec

TOY_LAYOUT = GroupSpec(name="toy", description="toy numbers", arrays=(
    ArraySpec(name="values", dtype="float64", shape=("n",)),
))


def _n_units(config) -> int:
    return int(os.environ.get("HOMEGRASP_TOY_UNITS", "6"))


def _numbers(ctx: UnitContext) -> None:
    delay = float(os.environ.get("HOMEGRASP_TOY_DELAY_S", "0"))
    if delay:
        time.sleep(delay)
    if ctx.key in os.environ.get("HOMEGRASP_TOY_REJECT", "").split(","):
        raise UnitRejected(f"toy unit {ctx.key} rejected on purpose")
    crash_dir = os.environ.get("HOMEGRASP_TOY_CRASH_ONCE_DIR")
    if crash_dir and ctx.key in os.environ.get("HOMEGRASP_TOY_CRASH", "").split(","):
        marker = Path(crash_dir) / f"{ctx.key}.crashed"
        if not marker.exists():
            marker.write_text("the worker process died here once")
            os.kill(os.getpid(), signal.SIGKILL)  # like an OOM kill: no exception, no cleanup
    if ctx.key in os.environ.get("HOMEGRASP_TOY_FAIL", "").split(","):
        raise RuntimeError(f"toy unit {ctx.key} fails on purpose")
    values = ctx.rng.normal(size=100 + ctx.config.grasps.target_count)
    write_group(ctx.out_dir / "numbers", TOY_LAYOUT, {"values": values})
    ctx.count("toy_values", values.size)


def _sums(ctx: UnitContext) -> None:
    import zarr

    src = ctx.inputs.unit_dir("toy.numbers", ctx.key) / "numbers"
    values = np.asarray(zarr.open_group(str(src), mode="r")["values"][...])
    (ctx.out_dir / "sum.json").write_text(json.dumps({"sum": float(values.sum()), "scale": ctx.config.objects.max_extent_m}))


def _sums_cost(config, key: str, inputs) -> float:
    """A dispatch estimate with ties (key number mod 3), from the committed inputs: u002, u005,
    u001, u004, u000, u003 for 6 units (ties keep the listing order); a unit without its input
    counts nothing."""
    if key not in inputs.keys("toy.numbers"):
        raise UnitRejected(f"{key} has no committed toy.numbers unit")
    return float(int(key[1:]) % 3)


def _total(ctx: UnitContext) -> None:
    keys = ctx.inputs.keys("toy.sums")
    total = sum(json.loads((ctx.inputs.unit_dir("toy.sums", k) / "sum.json").read_text())["sum"] for k in keys)
    (ctx.out_dir / "total.json").write_text(json.dumps({"keys": keys, "total": total}))


STAGES = (
    Stage(name="toy.numbers", inputs=(), config_sections=("grasps",), version="1",
          list_units=lambda c: [f"u{i:03d}" for i in range(_n_units(c))], run_unit=_numbers),
    Stage(name="toy.sums", inputs=("toy.numbers",), config_sections=("objects",), version="1",
          list_units=lambda c: [f"u{i:03d}" for i in range(_n_units(c))], run_unit=_sums,
          unit_inputs=lambda c, k: {"toy.numbers": [k]}, unit_cost=_sums_cost),
    Stage(name="toy.total", inputs=("toy.sums",), config_sections=(), version="1",
          list_units=lambda c: ["all"], run_unit=_total),
)
