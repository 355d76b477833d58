"""homegrasp stages: one module per algorithm of the thesis.

The registry below lists the stage modules in pipeline order; each defines a
module-level ``STAGE`` (``pipeline.stage.Stage``).
"""

from __future__ import annotations

import importlib
import importlib.util

from pipeline.stage import Stage

STAGE_MODULES: tuple[str, ...] = (
    "stages.object_preparation",   # objects.prepare   (SPEC §2)
    "stages.grasp_sampling",       # objects.grasps    (SPEC §2, antipodal + eps_FC)
    "stages.furniture",            # furniture.annotate (SPEC §3)
    "stages.scene_simulation",     # scenes.simulate   (SPEC §4-§6)
    "stages.balancing",            # dataset.balance   (SPEC §7)
)


def registry(extra: tuple[Stage, ...] = ()) -> dict[str, Stage]:
    """All stages by name, in pipeline order (plus ``extra`` ones, e.g. from tests)."""
    out: dict[str, Stage] = {}
    for mod_name in STAGE_MODULES:
        if importlib.util.find_spec(mod_name) is None:
            continue  # module not written yet
        stage = importlib.import_module(mod_name).STAGE
        out[stage.name] = stage
    for stage in extra:
        out[stage.name] = stage
    return out
