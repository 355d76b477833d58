"""A synthetic plugin stage of trivial units (``--stage-plugin tests/scale_stages.py``), for
the engine at scale (``bench/engine_scale.py``) and the tests of commands on plugin roots.

``scale.trivial``: ``HOMEGRASP_SCALE_UNITS`` units (default 10), keys ``t0000000`` ...; each
writes one small JSON file with a draw from its generator, so the engine's own costs
(planning, payloads, dispatch, commit, done records) are all that is measured.
"""

from __future__ import annotations

import json
import os

from homegrasp.pipeline.stage import Stage, UnitContext


def _keys(config) -> list[str]:
    return [f"t{i:07d}" for i in range(int(os.environ.get("HOMEGRASP_SCALE_UNITS", "10")))]


def _trivial(ctx: UnitContext) -> None:
    (ctx.out_dir / "value.json").write_text(json.dumps({"key": ctx.key, "value": float(ctx.rng.random())}))
    ctx.count("scale.units", 1)


STAGES = (
    Stage(name="scale.trivial", inputs=(), config_sections=(), version="1", list_units=_keys, run_unit=_trivial),
)
