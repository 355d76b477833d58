"""Domestic units of the ``scenes.simulate`` stage: Algorithms 5.1-5.3 for a batch of scenes, one shard per unit.

The stage itself (``simulate_stage``) runs a unit here unless ``config.tabletop`` is set.

Per scene (its own generator ``ctx.child_rng(scene_index)``): draw a furniture unit
of the split uniformly, drop objects (``scene_drop``), render n_i accepted views
(``rendering``) and add sensor noise (``sensor_noise``), test up to 300 grasps per
object in 12 orientations (``grasp_testing``), project the tested grasps into every
view (``contact_projection``). The unit writes all its scenes into one shard
(``pipeline.io.shards``). CPU seconds per step are counted as ``cpu_s.<step>``.

Only the drawn grasps whose visible contact passes the projection's visibility test in
some view are physics-tested (``contacts_visible_in_views``): the others could never be
stored, and the shard is the same as with every grasp tested. Committed input units are
read once per worker process (``cached_object`` / ``cached_grasps`` /
``cached_annotation``), keyed by the unit directory's stamp.

Unit keys: ``<split>-<batch:05d>``; batch b holds scenes b·k … b·k + k − 1 of the
split (k = scenes_per_shard). A drop that leaves no object is drawn again, a bounded
number of times, each draw recorded (``build_scene``). A scene that cannot be built
(no workspace, every object removed in every draw, ...) is kept in the shard's scene
list with its reason and no images; a unit none of whose scenes could be built is rejected with the reasons, and
so is a unit with a furniture URDF that pybullet refuses (``PhysicsError``). Any other
exception (a bug) propagates: the engine retries the unit, then records the failure --
it never becomes a note in a committed shard.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path

import numpy as np
from numcodecs import LZ4

from homegrasp.pipeline.io.furniture import read_annotation
from homegrasp.pipeline.io.objects import GraspTable, read_grasps, read_hulls, read_object
from homegrasp.pipeline.io.shards import SHARD_SCHEMA_VERSION, shard_writer, write_shard
from homegrasp.pipeline.io.zarr_groups import GroupWriter
from homegrasp.pipeline.seeding import child_rng, derive_entropy, unit_entropy
from homegrasp.pipeline.stage import UnitContext, UnitRejected
from homegrasp.schemas.config import HomegraspConfig
from homegrasp.schemas.config.scenes import DEFAULT_DROP_REDRAWS
from homegrasp.schemas.conventions import orientation_angles, rotation_about_x
from homegrasp.schemas.furniture import FurnitureAnnotation
from homegrasp.schemas.outcomes import SEG_FIRST_OBJECT
from homegrasp.schemas.shard import SHARD_LAYOUT, SceneDraw, SceneRecord, ShardAttrs
from homegrasp.stages.furniture.camera_regions import (
    sample_camera_origin,
    sample_look_to,
    sample_workspace_position,
    workspace_contains,
)
from homegrasp.stages.furniture.furniture_annotation import furniture_model
from homegrasp.stages.sim.physics import PhysicsError
from homegrasp.stages.sim.scene_model import FurnitureModel, PlacedObject, SettledScene

from .contact_projection import ContactsSeen, GraspRecords, visible_grasps
from .grasp_testing import GraspTester, circular_success_runs
from .rendering import DegenerateView, View, intrinsics, number_of_images, sample_views
from .scene_drop import CandidateObject, DropWorld, drop_objects, number_of_objects, world_points
from .sensor_noise import kinect_noise

NAME = "scenes.simulate"
OBJECTS_STAGE = "objects.prepare"
GRASPS_STAGE = "objects.grasps"
FURNITURE_STAGE = "furniture.annotate"
CLEAN, NOISY, SEGMENTATION = "images/depth_clean", "images/depth_noisy", "images/segmentation"
_NO_SEGMENTATION = np.zeros((0, 0), dtype=np.uint16)  # a view whose segmentation went to the shard writer
# Packs a rendered view's uint16 segmentation while the scene's other views render (~100x
# smaller; LZ4: ~0.1 ms per 640x480 image each way, zlib level 1 took ~1 ms). Not stored.
_SEGMENTATION_PACKER = LZ4(acceleration=1)
STEPS = ("drop", "render", "noise", "prefilter", "world_build", "physics", "visibility", "projection", "write")


# ---------------------------------------------------------------- unit keys
def _n_batches(config: HomegraspConfig, split: str) -> int:
    n = int(config.scenes.scenes_per_split.get(split, 0))
    k = config.scenes.scenes_per_shard
    return (n + k - 1) // k


def list_units(config: HomegraspConfig) -> list[str]:
    return [f"{split}-{b:05d}" for split in config.run.splits() for b in range(_n_batches(config, split))]


def scenes_of_unit(config: HomegraspConfig, key: str) -> tuple[str, list[int]]:
    """(split, scene indices within the split) of a unit key ``<split>-<batch>``."""
    split, _, batch = key.rpartition("-")
    if split not in config.scenes.scenes_per_split or not batch.isdigit():
        raise UnitRejected(f"unit key {key!r} is not <split>-<batch>")
    k = config.scenes.scenes_per_shard
    n = int(config.scenes.scenes_per_split[split])
    b = int(batch)
    return split, list(range(b * k, min((b + 1) * k, n)))


# ---------------------------------------------------------------- per-process cache
# A worker process (in-process, pool or Ray) runs many units that read the same committed
# input units: object records and hulls, grasp tables, furniture annotations. They are read
# once per process and kept here. A committed unit directory never changes in place (a redo
# renames a new directory into place), so its (path, inode, mtime) stamp names its content;
# a changed stamp reads the unit again. Cached values are shared: never mutate them.
def unit_stamp(unit_dir: Path) -> tuple[str, int, int]:
    """(absolute path, inode, mtime ns) of a committed unit directory: the key of its cached reads."""
    st = Path(unit_dir).stat()
    return str(Path(unit_dir).absolute()), st.st_ino, st.st_mtime_ns


@lru_cache(maxsize=16384)
def _cached_object(stamp: tuple[str, int, int]) -> tuple[str, CandidateObject]:
    unit = Path(stamp[0])
    rec = read_object(unit)
    hulls = tuple(_frozen(np.asarray(h, dtype=np.float64)) for h in read_hulls(unit))
    return rec.split, CandidateObject(object_id=rec.id, urdf_path=unit / rec.files.urdf, hulls=hulls,
                                      mass_kg=rec.mass_kg,
                                      friction=(rec.lateral_friction, rec.rolling_friction, rec.spinning_friction))


@lru_cache(maxsize=4096)
def _cached_grasps(stamp: tuple[str, int, int]) -> GraspTable:
    table = read_grasps(Path(stamp[0]))
    for name in ("contacts", "width", "eps_fc", "T_obj_tcp", "collision_free"):
        _frozen(getattr(table, name))
    return table


@lru_cache(maxsize=1024)
def _cached_annotation(stamp: tuple[str, int, int]) -> FurnitureAnnotation:
    return read_annotation(Path(stamp[0]))


def _frozen(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


def cached_object(unit_dir: Path) -> tuple[str, CandidateObject]:
    """(split, CandidateObject) of an ``objects.prepare`` unit, read once per process."""
    return _cached_object(unit_stamp(unit_dir))


def cached_grasps(unit_dir: Path) -> GraspTable:
    """The (read-only) ``GraspTable`` of an ``objects.grasps`` unit, read once per process."""
    return _cached_grasps(unit_stamp(unit_dir))


def cached_annotation(unit_dir: Path) -> FurnitureAnnotation:
    """The ``FurnitureAnnotation`` of a ``furniture.annotate`` unit, read once per process."""
    return _cached_annotation(unit_stamp(unit_dir))


def clear_input_cache() -> None:
    """Forget every cached input read of this process."""
    for f in (_cached_object, _cached_grasps, _cached_annotation):
        f.cache_clear()


def input_cache_info() -> dict[str, int]:
    """Hits and misses of the per-process input cache (for tests and benchmarks)."""
    infos = [f.cache_info() for f in (_cached_object, _cached_grasps, _cached_annotation)]
    return {"hits": sum(i.hits for i in infos), "misses": sum(i.misses for i in infos)}


# ---------------------------------------------------------------- inputs
@dataclass
class SplitInputs:
    """The committed objects (with grasps) and furniture units of one split."""

    objects: list[CandidateObject]
    object_dirs: dict[str, Path]       # object id -> objects.grasps unit dir
    furniture: list[tuple[str, Path]]  # (furniture key, unit dir), sorted by key
    _grasps: dict[str, object] = field(default_factory=dict)

    def grasps(self, object_id: str):
        if object_id not in self._grasps:
            self._grasps[object_id] = cached_grasps(self.object_dirs[object_id])
        return self._grasps[object_id]


def load_split_inputs(ctx: UnitContext, split: str) -> SplitInputs:
    return split_inputs(ctx.inputs, split)


def split_inputs(inputs, split: str) -> SplitInputs:
    """The committed objects with a grasp table and the furniture units of ``split``.

    ``inputs``: the unit's ``StageInputs`` (``ctx.inputs``) or any object with the same
    ``keys(stage)`` / ``unit_dir(stage, key)`` (e.g. ``pipeline.testing.committed_inputs``).
    """
    grasp_keys = set(inputs.keys(GRASPS_STAGE))
    objects, dirs = [], {}
    for key in inputs.keys(OBJECTS_STAGE):
        if key not in grasp_keys:
            continue  # no grasp table: it cannot be labelled
        obj_split, cand = cached_object(inputs.unit_dir(OBJECTS_STAGE, key))
        if obj_split != split:
            continue
        objects.append(cand)
        dirs[cand.object_id] = inputs.unit_dir(GRASPS_STAGE, key)
    return SplitInputs(objects=objects, object_dirs=dirs, furniture=split_furniture(inputs, split))


def split_furniture(inputs, split: str) -> list[tuple[str, Path]]:
    """(key, unit dir) of the committed furniture units of ``split``, sorted by key."""
    furniture = []
    for key in inputs.keys(FURNITURE_STAGE):
        unit = inputs.unit_dir(FURNITURE_STAGE, key)
        if cached_annotation(unit).split == split:
            furniture.append((key, unit))
    return furniture


def scene_furniture(rng: np.random.Generator, furniture: list[tuple[str, Path]]) -> Path:
    """The unit dir of the furniture unit a scene is built on: the first draw of its generator."""
    return furniture[int(rng.integers(len(furniture)))][1]


def unit_draws(config: HomegraspConfig, key: str, inputs) -> list[tuple[FurnitureAnnotation, int]]:
    """(annotation of the furniture unit, number of objects requested) of each scene of unit
    ``key``: the first two draws of the scene's own generator, exactly as ``simulate_scene`` and
    ``drop_objects`` make them ([] without furniture; a scene on furniture without a workspace
    or camera region requests none, as it is never dropped)."""
    split, indices = scenes_of_unit(config, key)
    furniture = split_furniture(inputs, split)
    if not furniture:
        return []
    entropy = unit_entropy(config.run.seed, NAME, key)
    out = []
    for i in indices:
        rng = child_rng(entropy, i)
        ann = cached_annotation(scene_furniture(rng, furniture))
        usable = bool(ann.workspaces and ann.camera_cells and ann.look_to_cells)
        out.append((ann, number_of_objects(ann.lambda_o, config.scenes.drop, rng) if usable else 0))
    return out


def unit_cost(config: HomegraspConfig, key: str, inputs) -> float:
    """The estimated cost of a unit, for dispatching the largest first (``Stage.unit_cost``):
    over its scenes, the objects the drop requests (drawn exactly, ``unit_draws``) × the
    expected images (λ_i of the furniture, at least ``render.min_images``): grasp tests and
    projections grow with objects × views. On the domestic benchmark the cost of one
    shelf's scenes went with the objects drawn (18 objects 145 CPU-s, 11 objects 64 CPU-s),
    which an expectation λ_o alone cannot tell apart."""
    return float(sum(n * max(ann.lambda_i, config.scenes.render.min_images)
                     for ann, n in unit_draws(config, key, inputs)))


# ---------------------------------------------------------------- one scene
@dataclass
class SceneOutput:
    record: SceneRecord
    object_pose: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))
    object_scale: np.ndarray = field(default_factory=lambda: np.zeros(0))
    depth_clean: list[np.ndarray] = field(default_factory=list)
    depth_noisy: list[np.ndarray] = field(default_factory=list)
    segmentation: list[np.ndarray] = field(default_factory=list)
    T_world_cam: list[np.ndarray] = field(default_factory=list)
    grasps: list[dict[str, np.ndarray]] = field(default_factory=list)  # per image
    empty_drop: bool = False  # failed because its drop left no object (a re-draw may build it)


@contextmanager
def _cpu(ctx: UnitContext, step: str) -> Iterator[None]:
    t0 = time.process_time()
    try:
        yield
    finally:
        ctx.count(f"cpu_s.{step}", time.process_time() - t0)


@dataclass(frozen=True)
class InstanceGrasps:
    """Grasps drawn for one settled instance, in the world frame (n rows)."""

    pick: np.ndarray          # (n,) int64, sorted rows of the object's grasp table
    T_world_tcp: np.ndarray   # (n, 4, 4) f64 at omega = 0
    contacts: np.ndarray      # (n, 2, 3) f64, m
    width: np.ndarray         # (n,) f64, m


def instance_grasps(table, obj: PlacedObject, max_grasps: int, rng: np.random.Generator) -> InstanceGrasps:
    """Draw min(``max_grasps``, N) rows of ``table`` (a ``GraspTable``, object frame) without
    replacement (one ``rng.choice`` call, rows sorted) and move them to the world by the
    instance's drop scale s (TCP position, contacts and width times s) and settled pose.
    An empty table draws nothing and leaves ``rng`` untouched."""
    n_all = len(table.width)
    if n_all == 0:
        return InstanceGrasps(np.zeros(0, np.int64), np.zeros((0, 4, 4)), np.zeros((0, 2, 3)), np.zeros(0))
    n = min(max_grasps, n_all)
    pick = np.sort(rng.choice(n_all, size=n, replace=False))
    s = obj.scale
    T_obj_tcp = np.array(table.T_obj_tcp[pick], dtype=np.float64)
    T_obj_tcp[:, :3, 3] *= s  # contacts, TCP position and width scale with the instance
    T_world_tcp = obj.T_world_obj @ T_obj_tcp
    contacts = (np.asarray(table.contacts[pick], dtype=np.float64) * s) @ obj.T_world_obj[:3, :3].T \
        + obj.T_world_obj[:3, 3]
    width = np.asarray(table.width[pick], dtype=np.float64) * s
    return InstanceGrasps(pick=pick, T_world_tcp=T_world_tcp, contacts=contacts, width=width)


# (placed instance, its drawn grasps) -> (n,) bool: the grasps whose labels can be stored
GraspFilter = Callable[[PlacedObject, "InstanceGrasps"], np.ndarray]


def tested_grasp_records(ctx: UnitContext, scene: SettledScene, inputs: SplitInputs, rng: np.random.Generator,
                         notes: list[str], visible_instances: set[int] | None = None,
                         grasp_filter: GraspFilter | None = None) -> GraspRecords:
    """Algorithm 5.2 for every instance of a settled scene, as one record per success run
    (or one per failed grasp), in the world frame.

    Instances outside ``visible_instances`` (no pixel in any view) cannot have a visible
    contact, so their grasps are drawn (keeping the generator's sequence) but not tested.
    ``grasp_filter`` (optional) selects, per instance, the drawn grasps that can reach the
    shard (``contacts_visible_in_views``): only those get physics trials and records. The
    others still go through the geometric checks, so the trial world of every target is
    the one all its drawn grasps choose, and a kept grasp's label does not depend on the
    filter.
    """
    cfg = ctx.config.scenes.grasp_test
    omegas = orientation_angles(cfg.orientations)
    cols: dict[str, list] = {k: [] for k in ("contacts", "T_world_tcp", "width", "success", "eps_fc", "instance",
                                             "grasp_index", "run_index", "orientation_index", "outcomes")}
    # No exception is turned into a note here: the tester loads the bodies the drop world
    # just loaded, so any error in it or in a trial is a bug -- it fails the unit (the
    # engine retries it, then records the failure) instead of committing a shard without labels.
    with GraspTester(scene, ctx.config.gripper, cfg) as tester:
        for obj in scene.objects:
            table = inputs.grasps(obj.object_id)
            n_all = len(table.width)
            if n_all == 0:
                notes.append(f"instance {obj.instance} ({obj.object_id}): no sampled grasps")
                continue
            drawn = instance_grasps(table, obj, cfg.max_grasps_per_object, rng)
            n, pick, T_world_tcp, contacts, width = (len(drawn.pick), drawn.pick, drawn.T_world_tcp, drawn.contacts,
                                                     drawn.width)
            if visible_instances is not None and obj.instance not in visible_instances:
                ctx.count("grasp_test.skipped_unseen_grasps", n)
                continue
            keep = np.ones(n, dtype=bool)
            if grasp_filter is not None:
                with _cpu(ctx, "visibility"):
                    keep = np.asarray(grasp_filter(obj, drawn), dtype=bool).reshape(n)
                ctx.count("grasp_test.skipped_invisible_grasps", int((~keep).sum()))
            result = tester.test(obj.instance, T_world_tcp, width, rng, simulate=keep)
            for step, seconds in result.cpu_s.items():
                ctx.count(f"cpu_s.{step}", seconds)
            for name, value in getattr(result, "counters", {}).items():
                ctx.count(f"grasp_test.{name}", value)
            outcomes = np.asarray(result.outcomes, dtype=np.uint8)
            for j in np.flatnonzero(keep):
                runs = circular_success_runs(outcomes[j])
                entries = [(r, o, True) for r, o in runs] if runs else [(0, 0, False)]
                for run, orient, ok in entries:
                    cols["contacts"].append(contacts[j])
                    cols["T_world_tcp"].append(T_world_tcp[j] @ _rot4(omegas[orient]))
                    cols["width"].append(width[j])
                    cols["success"].append(ok)
                    cols["eps_fc"].append(float(table.eps_fc[pick[j]]))
                    cols["instance"].append(obj.instance)
                    cols["grasp_index"].append(int(pick[j]))
                    cols["run_index"].append(run)
                    cols["orientation_index"].append(orient)
                    cols["outcomes"].append(outcomes[j])
    shapes = {"contacts": (0, 2, 3), "T_world_tcp": (0, 4, 4), "outcomes": (0, cfg.orientations)}
    arr = {k: (np.asarray(v) if v else np.zeros(shapes.get(k, (0,)))) for k, v in cols.items()}
    return GraspRecords(contacts=arr["contacts"].astype(np.float64), T_world_tcp=arr["T_world_tcp"].astype(np.float64),
                        width=arr["width"].astype(np.float64), success=arr["success"].astype(bool),
                        eps_fc=arr["eps_fc"].astype(np.float64), instance=arr["instance"].astype(np.int64),
                        grasp_index=arr["grasp_index"].astype(np.int64), run_index=arr["run_index"].astype(np.int64),
                        orientation_index=arr["orientation_index"].astype(np.int64),
                        outcomes=arr["outcomes"].astype(np.uint8))


def contacts_visible_in_views(views, K: np.ndarray, body_of_instance: np.ndarray, world,
                              cfg) -> GraspFilter:
    """A ``GraspFilter``: the drawn grasps whose nearer contact passes Algorithm 5.3's
    visibility test (steps 1-3, ``contact_projection.visible_contacts``) in at least one of
    ``views`` (``rendering.View``, clean depth). Every other grasp's records would be dropped
    by the projection of every image, so testing it cannot change the shard.

    K: (3, 3) intrinsics; body_of_instance: (n_inst,) pybullet body of each instance in
    ``world`` (the drop world, for the ray test); cfg: ``ProjectionConfig``.
    """
    return contacts_seen_filter(ContactsSeen(views, K, body_of_instance, world, cfg))


def contacts_seen_filter(seen: ContactsSeen) -> GraspFilter:
    """``contacts_visible_in_views`` over a ``ContactsSeen``, which keeps what each view sees
    of the drawn grasps for the projection of their records (``ContactsSeen.of_records``)."""
    def visible(obj: PlacedObject, drawn: InstanceGrasps) -> np.ndarray:
        return seen.visible(obj.instance, drawn.pick, drawn.contacts)
    return visible


def _rot4(omega: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rotation_about_x(np.array([omega]))[0]
    return T


@dataclass(frozen=True)
class SceneSite:
    """What a scene needs from its furniture unit: the static model, the expected counts
    (λ_o, λ_i) and the samplers of its workspaces and camera regions."""

    furniture_id: str
    model: FurnitureModel
    lambda_o: float
    lambda_i: float
    sample_position: Callable         # (rng) -> (workspace index, (3,) xyz)
    contains: Callable                # (workspace index, (n, 2) xy) -> (n,) bool
    sample_origin: Callable           # (rng) -> (3,) camera origin
    sample_look_to: Callable          # (rng) -> (3,) look-to point


def furniture_site(ann, unit_dir: Path) -> SceneSite:
    return SceneSite(furniture_id=ann.id, model=furniture_model(ann, unit_dir), lambda_o=ann.lambda_o,
                     lambda_i=ann.lambda_i, sample_position=lambda r: sample_workspace_position(ann, r),
                     contains=lambda i, xy: workspace_contains(ann, i, xy),
                     sample_origin=lambda r: sample_camera_origin(ann, r),
                     sample_look_to=lambda r: sample_look_to(ann, r))


def object_box_corners(scene: SettledScene) -> np.ndarray:
    """(n, 8, 3) world corners of the axis-aligned box around each settled instance's hulls."""
    out = []
    for o in scene.objects:
        pts = world_points(o.hulls, o.T_world_obj)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        out.append([[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    return np.asarray(out, dtype=np.float64).reshape(-1, 8, 3)


def simulate_scene(ctx: UnitContext, split: str, scene_index: int, inputs: SplitInputs,
                   images: GroupWriter | None = None) -> SceneOutput:
    """Draw the furniture unit of scene ``scene_index`` and build the scene on it (its image
    stacks streamed into ``images`` when given, see ``build_scene``)."""
    rng = ctx.child_rng(scene_index)
    entropy = [int(w) for w in derive_entropy(ctx.seed_entropy, scene_index)]
    scene_id = f"{split}-{scene_index:06d}"
    fdir = scene_furniture(rng, inputs.furniture)
    ann = cached_annotation(fdir)
    if not ann.workspaces:
        return failed_scene(scene_id, split, ann.id, entropy, f"furniture {ann.id} has no usable workspace")
    if not ann.camera_cells or not ann.look_to_cells:
        return failed_scene(scene_id, split, ann.id, entropy, f"furniture {ann.id} has an empty camera-origin or "
                                                              "look-to region")
    return build_scene(ctx, scene_id, split, entropy, furniture_site(ann, fdir), inputs, rng, images)


def failed_scene(scene_id: str, split: str, furniture_id: str, entropy: list[int], reason: str,
                 removals=(), n_requested: int = 0, notes=()) -> SceneOutput:
    """A scene that could not be built: kept in the shard's scene list with its reason, no images."""
    return SceneOutput(record=SceneRecord(scene_id=scene_id, split=split, furniture_id=furniture_id,
                                          seed_entropy=entropy, object_ids=[], n_objects_requested=n_requested,
                                          removals=list(removals), notes=[*notes, f"failed: {reason}"]))


def build_scene(ctx: UnitContext, scene_id: str, split: str, entropy: list[int], site: SceneSite,
                inputs: SplitInputs, rng: np.random.Generator, images: GroupWriter | None = None) -> SceneOutput:
    """Drop, render + noise, grasp test and projection of one scene on ``site``.

    ``images``: the unit's shard writer (``pipeline.io.shards.shard_writer``). When given, the
    scene's clean depth and segmentation are added to it once its views are rendered and
    each noisy depth once it is made, so a worker holds one scene's clean depth rather
    than every image of the unit three times; the output's image lists stay empty (its
    ``T_world_cam`` has one entry per image). Otherwise the images are in the output.

    A drop that leaves no object on the furniture (a physics outcome, not bad input) is
    drawn again on the same site, at most ``scenes.drop_redraws`` times: draw a >= 1 uses
    its own generator ``ctx.child_rng(scene_id, "redraw", a)``. Each earlier draw is
    recorded (``SceneRecord.redraws``) and counted (``scenes.redraws``); the record's
    ``seed_entropy`` is that of the draw that built the scene. A scene whose first draw
    succeeds is built, and written, exactly as without re-draws."""
    earlier: list[SceneDraw] = []
    last = ctx.config.scenes.drop_redraws
    for draw, draw_entropy, draw_rng in drop_draws(ctx, scene_id, entropy, rng):
        out = _build_scene_once(ctx, scene_id, split, draw_entropy, site, inputs, draw_rng, images)
        if not out.empty_drop or draw == last:
            break
        earlier.append(SceneDraw(draw=draw, seed_entropy=list(out.record.seed_entropy),
                                 n_objects_requested=out.record.n_objects_requested,
                                 removals=list(out.record.removals)))
    if earlier:
        out.record = out.record.model_copy(update={"redraws": earlier})
    return out


def drop_draws(ctx: UnitContext, scene_id: str, entropy: list[int], rng: np.random.Generator
               ) -> Iterator[tuple[int, list[int], np.random.Generator]]:
    """The draws of a scene whose drop may leave nothing: (draw, seed entropy words, generator),
    draw 0 the scene's own (``entropy``, ``rng``), then up to ``scenes.drop_redraws`` re-draws a
    with ``ctx.child_rng(scene_id, "redraw", a)``, each counted (``scenes.redraws``) when the
    caller asks for it. Dataset and evaluation scenes both draw again this way."""
    yield 0, entropy, rng
    for draw in range(1, ctx.config.scenes.drop_redraws + 1):
        ctx.count("scenes.redraws", 1)
        words = (scene_id, "redraw", draw)
        yield draw, [int(w) for w in derive_entropy(ctx.seed_entropy, *words)], ctx.child_rng(*words)


def _build_scene_once(ctx: UnitContext, scene_id: str, split: str, entropy: list[int], site: SceneSite,
                      inputs: SplitInputs, rng: np.random.Generator, images: GroupWriter | None) -> SceneOutput:
    cfg = ctx.config.scenes
    notes: list[str] = []
    try:
        dw = DropWorld(site.model, cfg.drop, renderer=cfg.render.renderer)
    except PhysicsError as exc:  # bad input: a furniture URDF pybullet refuses (any other error is a bug)
        raise UnitRejected(f"scene {scene_id}: furniture {site.furniture_id} does not load: {exc}") from None
    with dw:
        with _cpu(ctx, "drop"):
            drop = drop_objects(dw, scene_id, site.model, site.lambda_o, inputs.objects, site.sample_position,
                                site.contains, cfg.drop, rng)
        scene = drop.scene
        if not scene.objects:
            empty = failed_scene(scene_id, split, site.furniture_id, entropy, "every dropped object was removed",
                                 drop.removals, drop.n_requested)
            empty.empty_drop = True
            return empty
        if cfg.render.renderer == "egl" and dw.world.renderer_in_use != "egl":
            notes.append("EGL renderer unavailable: rendered with TinyRenderer")
        render_stats: dict[str, int] = {}
        seen: set[int] = set()       # instances some view shows
        packed: list[bytes] = []     # with ``images``: the views' segmentations, LZ4-packed (~100x) until written
        pack_s = [0.0]

        def keep(v: View) -> View:
            present = np.flatnonzero(np.bincount(v.segmentation.ravel()))  # the segment values shown (no sort)
            seen.update(int(x) - SEG_FIRST_OBJECT for x in present if x >= SEG_FIRST_OBJECT)
            if images is None:
                return v
            t0 = time.process_time()
            packed.append(_SEGMENTATION_PACKER.encode(np.ascontiguousarray(v.segmentation, dtype=np.uint16)))
            pack_s[0] += time.process_time() - t0
            return replace(v, segmentation=_NO_SEGMENTATION)

        try:
            with _cpu(ctx, "render"):
                views, n_rejected = sample_views(dw.world, number_of_images(site.lambda_i, cfg.render, rng),
                                                 cfg.render, dw.segment_of_body(drop.bodies), site.sample_origin,
                                                 site.sample_look_to, rng, object_box_corners(scene), render_stats,
                                                 keep)
            ctx.count("cpu_s.render", -pack_s[0])  # packing is part of writing the shard
            ctx.count("cpu_s.write", pack_s[0])
            for name, value in render_stats.items():
                ctx.count(f"render.{name}", value)
        except DegenerateView as exc:  # the camera regions only give vertical view directions
            return failed_scene(scene_id, split, site.furniture_id, entropy, f"no camera view: {exc}",
                                drop.removals, drop.n_requested, notes)
        if not seen:
            notes.append("no view sees an object")
        if images is not None:
            # Every view of the scene is rendered: its images go into the shard (the views keep
            # pose and clean depth, which the visibility test and the projection read).
            with _cpu(ctx, "write"):
                for v, seg in zip(views, packed, strict=True):
                    images.add_image(SEGMENTATION, np.frombuffer(_SEGMENTATION_PACKER.decode(seg), np.uint16)
                                     .reshape(v.depth.shape))
                    images.add_image(CLEAN, v.depth)
            packed.clear()
        noisy: list[np.ndarray] = []
        noisy_valid: list[bytes] = []  # with ``images``: where each noisy depth is valid, bit-packed (1/32 of it)
        for v in views:
            with _cpu(ctx, "noise"):
                dn = kinect_noise(v.depth, cfg.noise, rng)
            if images is None:
                noisy.append(dn)
                continue
            with _cpu(ctx, "write"):
                images.add_image(NOISY, dn)
            with _cpu(ctx, "projection"):
                noisy_valid.append(np.packbits(dn > 0).tobytes())
            del dn
        K = intrinsics(cfg.render)
        body_of_instance = np.array([drop.bodies[i] for i in range(len(scene.objects))], dtype=np.int64)
        # Steps 1-3 of the projection for every drawn grasp of a seen instance in every view:
        # they select the grasps worth a physics trial and are kept for the records' projection.
        contacts_seen = ContactsSeen(views, K, body_of_instance, dw.world, cfg.projection)
        records = tested_grasp_records(ctx, scene, inputs, rng, notes, seen, contacts_seen_filter(contacts_seen))
        per_image = []
        with _cpu(ctx, "projection"):
            for j, v in enumerate(views):
                dn = noisy[j] if images is None else \
                    np.unpackbits(np.frombuffer(noisy_valid[j], np.uint8), count=v.depth.size).reshape(v.depth.shape)
                per_image.append(visible_grasps(records, v.T_world_cam, K, v.depth, dn, body_of_instance, dw.world,
                                                cfg.projection, contacts_seen.of_records(records, j)))
    ctx.count("scenes", 1)
    ctx.count("images", len(views))
    ctx.count("grasp_records", len(records))
    ctx.count("visible_grasps", sum(len(g["uv"]) for g in per_image))
    record = SceneRecord(scene_id=scene_id, split=split, furniture_id=site.furniture_id, seed_entropy=entropy,
                         object_ids=[o.object_id for o in scene.objects], n_objects_requested=drop.n_requested,
                         removals=drop.removals, n_images_rejected=n_rejected, notes=notes)
    return SceneOutput(record=record, object_pose=np.stack([o.T_world_obj for o in scene.objects]),
                       object_scale=np.array([o.scale for o in scene.objects]),
                       depth_clean=[v.depth for v in views] if images is None else [], depth_noisy=noisy,
                       segmentation=[v.segmentation for v in views] if images is None else [],
                       T_world_cam=[v.T_world_cam for v in views], grasps=per_image)


# ---------------------------------------------------------------- shard assembly
def shard_arrays(outputs: list[SceneOutput], K: np.ndarray, height: int, width: int,
                 streamed: bool = False) -> dict[str, np.ndarray]:
    """Concatenate scene outputs into SHARD_LAYOUT columns ("group/array" keys); without the
    image stacks when they were ``streamed`` into the shard writer (``build_scene(images=)``)."""
    n_inst = [len(o.object_scale) for o in outputs]
    arrays: dict[str, np.ndarray] = {
        "scenes/object_offsets": np.concatenate([[0], np.cumsum(n_inst)]).astype(np.int64),
        "scenes/object_pose": np.concatenate([o.object_pose.reshape(-1, 4, 4) for o in outputs]) if outputs else np.zeros((0, 4, 4)),
        "scenes/object_scale": np.concatenate([o.object_scale for o in outputs]) if outputs else np.zeros(0),
    }
    n_img = sum(len(o.T_world_cam) for o in outputs)
    if not streamed:
        stack = lambda xs, dt: np.stack(xs).astype(dt) if xs else np.zeros((0, height, width), dtype=dt)  # noqa: E731
        arrays[CLEAN] = stack([d for o in outputs for d in o.depth_clean], np.float32)
        arrays[NOISY] = stack([d for o in outputs for d in o.depth_noisy], np.float32)
        arrays[SEGMENTATION] = stack([s for o in outputs for s in o.segmentation], np.uint16)
    arrays["images/intrinsics"] = np.broadcast_to(K, (n_img, 3, 3)).copy()
    arrays["images/T_world_cam"] = (np.stack([t for o in outputs for t in o.T_world_cam]) if n_img
                                    else np.zeros((0, 4, 4)))
    arrays["images/scene_index"] = np.array([i for i, o in enumerate(outputs) for _ in o.T_world_cam], dtype=np.int32)
    per_image = [g for o in outputs for g in o.grasps]
    counts = [len(g["uv"]) for g in per_image]
    arrays["images/grasp_offsets"] = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    for spec in SHARD_LAYOUT.subgroup("grasps").arrays:
        parts = [g[spec.name] for g in per_image]
        shape = tuple(d if isinstance(d, int) else 0 for d in spec.shape)
        arrays[f"grasps/{spec.name}"] = (np.concatenate(parts) if parts else np.zeros(shape, dtype=spec.dtype))
    return arrays


def run_unit(ctx: UnitContext) -> None:
    cfg = ctx.config.scenes
    split, indices = scenes_of_unit(ctx.config, ctx.key)
    if not indices:
        raise UnitRejected(f"unit {ctx.key} holds no scene")
    for step in STEPS:  # every done record lists every step, even one that cost nothing
        ctx.count(f"cpu_s.{step}", 0.0)
    inputs = load_split_inputs(ctx, split)
    if not inputs.furniture:
        raise UnitRejected(f"no committed furniture unit of split {split!r}")
    if not inputs.objects:
        raise UnitRejected(f"no committed object with grasps of split {split!r}")
    images = shard_writer(ctx.out_dir, ctx.config.store)
    outputs = [simulate_scene(ctx, split, i, inputs, images) for i in indices]
    if not any(o.T_world_cam for o in outputs):
        reasons = "; ".join(f"{o.record.scene_id}: {o.record.notes[-1]}"
                            + (f" (also in {len(o.record.redraws)} re-draws)" if o.record.redraws else "")
                            for o in outputs)
        raise UnitRejected(f"no scene of {ctx.key} could be built ({reasons})")
    with _cpu(ctx, "write"):
        arrays = shard_arrays(outputs, intrinsics(cfg.render), cfg.render.height, cfg.render.width, streamed=True)
        attrs = ShardAttrs(schema_version=SHARD_SCHEMA_VERSION, unit_key=ctx.key, scenes=[o.record for o in outputs],
                           image_width=cfg.render.width, image_height=cfg.render.height,
                           reference_mode=cfg.grasp_test.reference_mode)
        write_shard(ctx.out_dir, arrays, attrs, ctx.config.store, images)


def drop_redraws_salts(config: HomegraspConfig, keys: Iterable[str]) -> dict[str, str]:
    """``scenes.drop_redraws`` enters the fingerprints of the units ``keys`` (scenes that re-draw
    an empty drop: dataset and evaluation scenes) only when it differs from its default: with
    the default, a unit keeps the fingerprint it had before re-draws existed (its bytes differ
    only if one of its drops left nothing, which then failed the scene)."""
    if config.scenes.drop_redraws == DEFAULT_DROP_REDRAWS:
        return {}
    return {k: f"drop_redraws={config.scenes.drop_redraws}" for k in keys}


def unit_salts(config: HomegraspConfig) -> dict[str, str]:
    """``drop_redraws_salts`` of this stage's units."""
    return drop_redraws_salts(config, list_units(config))
