"""The ``scenes.simulate`` stage: one declaration that dispatches each unit on ``config.tabletop``.

- ``config.tabletop`` unset: domestic scenes, a batch of scenes per unit (keys
  ``<split>-<batch>``), Algorithms 5.1-5.3 in ``scene_simulation``;
- ``config.tabletop`` set: one object of the split in its stable poses on a plane, in units of
  at most ``tabletop.images_per_unit`` images (keys ``<split>-<object id>-p<pose slot>[-<batch>]``),
  SPEC §9, in ``stages.tabletop.tabletop_scenes``.

Both write the same shard layout, so the checks, ``check --deep``, the balancing stage and
the loader views read either. With ``objects.select`` configured both use only the selected
objects (domestic: the inputs are restricted to them; tabletop: a unit of another object is
rejected).

Fingerprints: version and config sections are the domestic ones; a tabletop unit adds the
tabletop and grasps sections as its salt (``tabletop_scenes.unit_salts``), so committed
domestic units keep their fingerprints; a domestic unit adds ``scenes.drop_redraws`` only
when it is not the default (``scene_simulation.unit_salts``).
"""

from __future__ import annotations

import dataclasses

from homegrasp.pipeline.inputs import StageInputs
from homegrasp.pipeline.stage import Stage, UnitContext, UnitLayout, UnitRejected
from homegrasp.schemas.config import HomegraspConfig
from homegrasp.schemas.shard import SHARD_LAYOUT
from homegrasp.stages.objects import object_selection
from homegrasp.stages.tabletop import tabletop_scenes

from . import scene_simulation
from .deep_check import check_deep
from .shard_check import check_shard


def list_units(config: HomegraspConfig) -> list[str]:
    if config.tabletop is not None:
        return tabletop_scenes.list_units(config)
    return scene_simulation.list_units(config)


def unit_salts(config: HomegraspConfig) -> dict[str, str]:
    if config.tabletop is not None:
        return tabletop_scenes.unit_salts(config)
    return scene_simulation.unit_salts(config)


def unit_cost(config: HomegraspConfig, key: str, inputs: StageInputs) -> float:
    """The unit's estimated cost (dispatch largest first): domestic, ``scene_simulation.unit_cost``;
    tabletop units are of one size (1 each: the listing order)."""
    if config.tabletop is not None:
        return 1.0
    return scene_simulation.unit_cost(config, key, inputs)


def selected_inputs(inputs: StageInputs, selected: set[str]) -> StageInputs:
    """A unit's inputs showing only the objects of the committed ``objects.select`` unit among
    the prepared objects and grasp tables (everything else unchanged)."""
    return (inputs.restricted(scene_simulation.OBJECTS_STAGE, selected)
            .restricted(scene_simulation.GRASPS_STAGE, selected))


def _selected(ctx: UnitContext) -> set[str] | None:
    """The selected object ids when ``objects.select`` is configured (None: every object)."""
    if ctx.config.objects.select is None:
        return None
    ids = object_selection.selected_ids(ctx.inputs)
    if ids is None:
        raise UnitRejected("objects.select is configured but no objects.select unit is committed")
    return ids


def run_unit(ctx: UnitContext) -> None:
    selected = _selected(ctx)
    if ctx.config.tabletop is not None:
        tabletop_scenes.run_unit(ctx, selected)
        return
    if selected is not None:
        ctx = dataclasses.replace(ctx, inputs=selected_inputs(ctx.inputs, selected))
    scene_simulation.run_unit(ctx)


STAGE = Stage(
    name=scene_simulation.NAME,
    inputs=(scene_simulation.OBJECTS_STAGE, scene_simulation.GRASPS_STAGE, scene_simulation.FURNITURE_STAGE,
            object_selection.NAME),
    config_sections=("gripper", "scenes", "!scenes.scenes_per_split", "!scenes.drop_redraws"),
    version="1",
    list_units=list_units,
    run_unit=run_unit,
    unit_salts=unit_salts,
    unit_cost=unit_cost,
    layouts=(UnitLayout("", SHARD_LAYOUT),),
    checks=(check_shard,),
    deep_check=check_deep,
    description="Algorithms 5.1-5.3: drop, render + noise, 12-orientation grasp test, contact projection, one shard "
                "per unit. With config.tabletop: single objects in their stable poses on a plane, cameras on a "
                "sphere, static labels (SPEC §9).",
)
