"""homegrasp stages: one module per algorithm of the thesis.

``STAGE_MODULES`` maps each stage name to the module defining its ``STAGE``
(``pipeline.stage.Stage``), in pipeline order. Modules are imported only when a
stage is needed, so a run of some stages never imports the others.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator, Mapping

from homegrasp.pipeline.stage import Stage

STAGE_MODULES: dict[str, str] = {
    "objects.prepare": "homegrasp.stages.objects.object_preparation",     # SPEC §2: load, clean, CoACD, mass, stable poses
    "objects.grasps": "homegrasp.stages.objects.grasp_sampling",          # SPEC §2: antipodal sampling + eps_FC
    "furniture.annotate": "homegrasp.stages.furniture.furniture_annotation",           # SPEC §3: workspaces, camera regions
    "scenes.simulate": "homegrasp.stages.scenes.scene_simulation",       # SPEC §4-§6: Alg. 5.1, 5.2, 5.3
    "dataset.balance": "homegrasp.stages.dataset.balancing",              # SPEC §7
}


class StageRegistry(Mapping):
    """Stage name -> Stage, importing stage modules lazily; ``extra`` stages (plugins) first-class."""

    def __init__(self, extra: tuple[Stage, ...] = ()):
        self._extra = {s.name: s for s in extra}
        self._loaded: dict[str, Stage] = {}

    def __getitem__(self, name: str) -> Stage:
        if name in self._extra:
            return self._extra[name]
        if name not in STAGE_MODULES:
            raise KeyError(name)
        if name not in self._loaded:
            stage = importlib.import_module(STAGE_MODULES[name]).STAGE
            if stage.name != name:
                raise RuntimeError(f"{STAGE_MODULES[name]} defines stage {stage.name!r}, registered as {name!r}")
            self._loaded[name] = stage
        return self._loaded[name]

    def __iter__(self) -> Iterator[str]:
        yield from STAGE_MODULES
        yield from (n for n in self._extra if n not in STAGE_MODULES)

    def __len__(self) -> int:
        return len(set(STAGE_MODULES) | set(self._extra))

    def __contains__(self, name: object) -> bool:
        return name in STAGE_MODULES or name in self._extra


def registry(extra: tuple[Stage, ...] = ()) -> StageRegistry:
    """All stages by name, in pipeline order (plus ``extra`` ones, e.g. from tests)."""
    return StageRegistry(extra)
