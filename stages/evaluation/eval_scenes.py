"""The ``evaluation.scenes`` stage: one evaluation scene per unit (SPEC §10, thesis §5.4.1-§5.4.2).

- ``tabletop`` (sim-tabletop): a ``workspace_size_m`` square on the floor plane (centre at the
  world origin), n = ``objects_per_scene[i % len]`` objects of ``object_split`` dropped one at a
  time at uniform positions in the square with uniformly random orientations ("piled"; drop
  rules of Algorithm 5.1: 0.01 m clearance, settle, remove what left the square). The
  "furniture" is an empty static link (``plane.urdf``, written into the unit).
- ``domestic`` (sim-domestic): a furniture unit of ``furniture_split`` drawn uniformly and the
  dataset's drop (Algorithm 5.1, ``scenes.drop``, λ_o of the unit).

The unit writes ``scene.json`` (``schemas.evaluation.EvalScene``): the settled instances with
their poses (world, m) and scales. Its generator is the unit's (master seed, stage, key), so a
scene is the same whatever proposer is evaluated on it. A scene none of whose objects
stayed is rejected with the removals as the reason.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from homegrasp.pipeline.io.evaluation import PLANE_URDF, SCENE_FILE, read_eval_scene, write_eval_scene, write_plane_urdf
from homegrasp.pipeline.io.furniture import read_annotation
from homegrasp.pipeline.stage import Stage, UnitContext, UnitRejected
from homegrasp.schemas.config import SPLITS, HomegraspConfig
from homegrasp.schemas.config.evaluation import EvaluationConfig
from homegrasp.schemas.evaluation import EvalObject, EvalScene
from homegrasp.schemas.shard import SceneDraw
from homegrasp.schemas.tolerances import ROTATION_ATOL
from homegrasp.stages.scenes.scene_drop import DropWorld, drop_objects
from homegrasp.stages.scenes.scene_simulation import (
    FURNITURE_STAGE,
    GRASPS_STAGE,
    OBJECTS_STAGE,
    SplitInputs,
    drop_draws,
    drop_redraws_salts,
    furniture_site,
    split_inputs,
)
from homegrasp.stages.sim.physics import PhysicsError
from homegrasp.stages.sim.scene_model import FurnitureModel

NAME = "evaluation.scenes"
PLANE_ID = "plane"


def scene_keys(config: HomegraspConfig) -> list[str]:
    """``scene-00000`` ... (none while ``evaluation.setup`` is ``none``)."""
    ev = config.evaluation
    return [] if ev.setup == "none" else [f"scene-{i:05d}" for i in range(ev.n_scenes)]


def scene_index(key: str) -> int:
    head, _, num = key.rpartition("-")
    if head != "scene" or not num.isdigit():
        raise UnitRejected(f"unit key {key!r} is not scene-<index>")
    return int(num)


def eval_inputs(inputs, split: str) -> SplitInputs:
    """Committed objects (with grasp tables) and furniture of ``split`` (``all``: every split)."""
    if split != "all":
        return split_inputs(inputs, split)
    parts = [split_inputs(inputs, s) for s in SPLITS]
    return SplitInputs(objects=[o for p in parts for o in p.objects],
                       object_dirs={k: v for p in parts for k, v in p.object_dirs.items()},
                       furniture=sorted(f for p in parts for f in p.furniture))


# ---------------------------------------------------------------- tabletop geometry
def plane_model(unit_dir: Path) -> FurnitureModel:
    """The tabletop's static "furniture": no geometry (the floor plane is the support)."""
    return FurnitureModel(furniture_id=PLANE_ID, urdf_path=Path(unit_dir) / PLANE_URDF,
                          box_sizes=np.zeros((0, 3)), T_world_box=np.zeros((0, 4, 4)))


@dataclass(frozen=True)
class SquareWorkspace:
    """An axis-aligned square workspace of side ``size`` (m) centred at ``center`` (world): drop
    positions are uniform in the square; points count as on the workspace up to ``margin`` outside
    it (an object near the edge may overhang it: the plane goes on)."""

    center: np.ndarray  # (3,)
    size: float
    margin: float = 0.0

    def sample_position(self, rng: np.random.Generator) -> tuple[int, np.ndarray]:
        xy = self.center[:2] + rng.uniform(-self.size / 2, self.size / 2, size=2)
        return 0, np.array([xy[0], xy[1], self.center[2]])

    def contains(self, index: int, points_xy: np.ndarray) -> np.ndarray:
        d = np.abs(np.asarray(points_xy, dtype=np.float64).reshape(-1, 2) - self.center[:2])
        return np.all(d <= self.size / 2 + self.margin, axis=1)


def tabletop_camera_origin(center: np.ndarray, distance_m: float, inclination_rad: float, azimuth_rad: float
                           ) -> np.ndarray:
    """(3,) camera origin on the sphere about ``center`` (world, m): distance d, inclination φ from
    the vertical, azimuth θ about world z (thesis §5.4.1: d = 0.6 m, φ = 60°, θ ~ U[0, 2π))."""
    s = np.sin(inclination_rad)
    return np.asarray(center, dtype=np.float64) + distance_m * np.array(
        [s * np.cos(azimuth_rad), s * np.sin(azimuth_rad), np.cos(inclination_rad)])


def objects_requested(ev: EvaluationConfig, index: int) -> int:
    return int(ev.objects_per_scene[index % len(ev.objects_per_scene)])


# ---------------------------------------------------------------- the unit
def run_unit(ctx: UnitContext) -> None:
    ev = ctx.config.evaluation
    if ev.setup == "none":
        raise UnitRejected("evaluation.setup is none")
    index = scene_index(ctx.key)
    objs = eval_inputs(ctx.inputs, ev.object_split)
    if not objs.objects:
        raise UnitRejected(f"no committed object with grasps of split {ev.object_split!r}")
    rng = ctx.rng
    drop_cfg = ctx.config.scenes.drop
    center = np.zeros(3)
    if ev.setup == "tabletop":
        write_plane_urdf(ctx.out_dir)
        model = plane_model(ctx.out_dir)
        square = SquareWorkspace(center=center, size=ev.workspace_size_m, margin=ev.workspace_margin_m)
        n = objects_requested(ev, index)
        drop_cfg = drop_cfg.model_copy(update={"min_objects": n, "max_objects": n,
                                               "upright_probability": ev.tabletop_upright_probability})
        furniture_id, lambda_o = PLANE_ID, float(n)
        sample_position, contains = square.sample_position, square.contains
        heights = {0: float(center[2])}
    else:
        furniture = eval_inputs(ctx.inputs, ev.furniture_split).furniture
        if not furniture:
            raise UnitRejected(f"no committed furniture unit of split {ev.furniture_split!r}")
        fkey, fdir = furniture[int(rng.integers(len(furniture)))]
        ann = read_annotation(fdir)
        if not ann.workspaces:
            raise UnitRejected(f"furniture {ann.id} has no usable workspace")
        site = furniture_site(ann, fdir)
        model, furniture_id, lambda_o = site.model, fkey, site.lambda_o
        sample_position, contains = site.sample_position, site.contains
        heights = {i: float(w.height) for i, w in enumerate(ann.workspaces)}
    scene = drop_eval_scene(ctx, model, furniture_id, lambda_o, objs.objects, sample_position, contains, drop_cfg,
                            heights, center, rng)
    ctx.count("objects", len(scene.objects))
    write_eval_scene(ctx.out_dir, scene)


def drop_eval_scene(ctx: UnitContext, model: FurnitureModel, furniture_id: str, lambda_o: float, candidates,
                    sample_position, contains, drop_cfg, heights: dict[int, float], center: np.ndarray,
                    rng: np.random.Generator) -> EvalScene:
    """The settled evaluation scene of unit ``ctx.key``: objects dropped on ``model`` (Alg. 5.1's drop).

    A drop that leaves no object (a physics outcome, not bad input) is drawn again on the same
    support, at most ``scenes.drop_redraws`` times, as the dataset's scenes are
    (``scene_simulation.build_scene``): draw a >= 1 uses ``ctx.child_rng(key, "redraw", a)``, the
    earlier draws are recorded (``EvalScene.redraws``) and counted (``scenes.redraws``). A scene whose
    first draw leaves an object is written exactly as before re-draws existed."""
    ev = ctx.config.evaluation
    draws: list[SceneDraw] = []
    for draw, entropy, draw_rng in drop_draws(ctx, ctx.key, [int(w) for w in ctx.seed_entropy], rng):
        try:
            dw = DropWorld(model, drop_cfg, renderer=ctx.config.scenes.render.renderer)
        except PhysicsError as exc:
            raise UnitRejected(f"furniture {furniture_id} does not load: {exc}") from None
        with dw:
            drop = drop_objects(dw, ctx.key, model, lambda_o, candidates, sample_position, contains, drop_cfg,
                                draw_rng)
        objects = [EvalObject(instance=o.instance, object_id=o.object_id, scale=o.scale,
                              T_world_obj=np.asarray(o.T_world_obj).tolist(), workspace_index=o.workspace_index,
                              workspace_height_m=heights.get(o.workspace_index, 0.0))
                   for o in drop.scene.objects]
        if objects:
            return EvalScene(scene_id=ctx.key, setup=ev.setup, split=ev.object_split, furniture_id=furniture_id,
                             seed_entropy=entropy, n_objects_requested=drop.n_requested, objects=objects,
                             removals=drop.removals, workspace_center=np.asarray(center).tolist(), redraws=draws)
        draws.append(SceneDraw(draw=draw, seed_entropy=entropy, n_objects_requested=drop.n_requested,
                               removals=list(drop.removals)))
        if draw == ctx.config.scenes.drop_redraws:
            break
    reasons = ", ".join(sorted({r.reason for d in draws for r in d.removals})) or "none placed"
    raise UnitRejected(f"scene {ctx.key}: every dropped object was removed in {len(draws)} draw(s) ({reasons})")


def check_scene_unit(unit_dir: Path, data: dict, ctx) -> list[tuple[str, object, str]]:
    """``homegrasp check``: scene.json is an EvalScene; instances numbered 0..n-1; poses rigid."""
    try:
        scene = read_eval_scene(unit_dir)
    except (OSError, ValueError) as exc:
        return [(SCENE_FILE, None, f"not a valid evaluation scene: {str(exc).splitlines()[0]}")]
    out: list[tuple[str, object, str]] = []
    if [o.instance for o in scene.objects] != list(range(len(scene.objects))):
        out.append((SCENE_FILE, None, "instances are not numbered 0..n-1"))
    for o in scene.objects:
        T = np.asarray(o.T_world_obj, dtype=np.float64)
        R = T[:3, :3] if T.shape == (4, 4) else np.zeros((3, 3))
        if T.shape != (4, 4) or not np.allclose(R.T @ R, np.eye(3), atol=ROTATION_ATOL) or not np.allclose(T[3], [0, 0, 0, 1]):
            out.append((SCENE_FILE, o.instance, "T_world_obj is not a rigid transform"))
    return out


def unit_salts(config: HomegraspConfig) -> dict[str, str]:
    """``scene_simulation.drop_redraws_salts`` of the evaluation scenes."""
    return drop_redraws_salts(config, scene_keys(config))


STAGE = Stage(
    name=NAME,
    inputs=(OBJECTS_STAGE, GRASPS_STAGE, FURNITURE_STAGE),
    config_sections=("evaluation", "scenes.drop", "!evaluation.n_scenes", "!evaluation.proposer",
                     "!evaluation.proposer_options", "!evaluation.max_consecutive_failures",
                     "!evaluation.max_attempts_per_object", "!evaluation.settle_after_removal_s",
                     "!evaluation.bootstrap_samples", "!evaluation.confidence", "!evaluation.report_seed",
                     "!evaluation.camera_distance_m", "!evaluation.camera_inclination_deg"),
    version="1",
    list_units=scene_keys,
    run_unit=run_unit,
    unit_salts=unit_salts,
    checks=(check_scene_unit,),
    description="Evaluation scenes (SPEC §10): tabletop piles on a 0.30 m square or domestic drops on test furniture.",
)
