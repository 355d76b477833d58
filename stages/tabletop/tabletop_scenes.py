"""Tabletop scenes (SPEC §9; thesis §3.3.1 Alg. 3.1 VG-dset, §4.3 GP-net) as ``scenes.simulate`` units.

With ``config.tabletop`` set, the ``scenes.simulate`` stage (``stages.scenes.simulate_stage``)
runs its units here instead of in the domestic ``scene_simulation``: same name, layout, shard
writer and checks, so the balancing stage, the loader views, ``inspect``, ``stats`` and
``check --deep`` read tabletop shards as they are. One *scene* per used stable pose of an
object (probability >= ``min_pose_probability``, at most ``max_stable_poses``); the units are
bounded by ``images_per_unit`` (``unit_slices``): a unit holds m = images_per_unit //
images_per_pose consecutive pose slots of one object (key ``<split>-<object id>-p<first slot>``),
or, when a pose has more images than that, one batch of ``images_per_unit`` images of one pose
(key ``<split>-<object id>-p<slot>-<batch>``). The keys come from the configuration alone, so
an object with fewer used poses than ``max_stable_poses`` has units whose slots hold no pose:
they are committed as empty shards (no scene, no image), never as failures.

1. the object rests in the pose on the plane z = 0 (world frame), its centre of mass above
   the workspace origin (0, 0, 0): T_world_obj = T_plane_obj with x = y = 0;
2. ``images_per_pose`` cameras on the sphere about the origin (``camera_sphere_pose``);
   clean depth, segmentation and Kinect-model noisy depth (``scenes.render`` / ``scenes.noise``);
3. static labels of the object's grasp table (``static_labels``), then the visible grasps
   of each image (Alg. 5.3 projection, ``contact_projection.visible_grasps``).

Frames: world z up, plane z = 0; grasp and camera frames as in ``schemas.conventions``.
Randomness: everything of an object derives from the entropy of (master seed, stage,
``<split>-<object id>``) (``object_entropy``), never from the unit key, so the bytes of an image
do not depend on how the object's images are cut into units: the ε_Q noise of the grasp table
from its child ``"eps_q"``, the scene of stable pose k from its child k (the scene record's
``seed_entropy``) and image i of that pose from the scene's child i (camera pose, noise, ω).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import fcl
import numpy as np

from homegrasp.object_sets import resolve_sets
from homegrasp.pipeline.io.objects import GraspTable, read_grasps, read_hulls, read_object
from homegrasp.pipeline.io.shards import SHARD_SCHEMA_VERSION, shard_writer, write_shard
from homegrasp.pipeline.io.zarr_groups import GroupWriter
from homegrasp.pipeline.seeding import derive_entropy, unit_entropy
from homegrasp.pipeline.stage import UnitContext, UnitRejected
from homegrasp.schemas.config import HomegraspConfig
from homegrasp.schemas.config.grasps import RobustnessNoise
from homegrasp.schemas.config.tabletop import CameraSphereConfig, FerrariCannyConfig, TabletopConfig
from homegrasp.schemas.conventions import (
    DegenerateView,
    look_at,
    orientation_angles,
    project,
    rotation_about_x,
)
from homegrasp.schemas.objects import ObjectRecord
from homegrasp.schemas.outcomes import SEG_FIRST_OBJECT, SEG_FLOOR, Outcome
from homegrasp.schemas.shard import PLANE_SUPPORT_ID, SceneRecord, ShardAttrs
from homegrasp.schemas.tolerances import IN_FRONT_M, NORM_FLOOR
from homegrasp.stages.objects.force_closure import robust_ferrari_canny
from homegrasp.stages.objects.grasp_sampling import load_prepared_mesh
from homegrasp.stages.scenes import scene_simulation
from homegrasp.stages.scenes.contact_projection import GraspRecords, nearer_contact, visible_grasps
from homegrasp.stages.scenes.grasp_testing import circular_success_runs
from homegrasp.stages.scenes.rendering import intrinsics, render
from homegrasp.stages.scenes.scene_simulation import CLEAN, NOISY, SEGMENTATION, SceneOutput, shard_arrays, unit_stamp
from homegrasp.stages.scenes.sensor_noise import kinect_noise
from homegrasp.stages.sim.gripper_collision import (
    BoxGripper,
    Obstacle,
    box_gripper,
    convex_gripper,
    merge_obstacles,
    obstacle_from_hulls,
    pieces_collide,
    poses_collide,
)
from homegrasp.stages.sim.gripper_model import GripperModel, load_gripper
from homegrasp.stages.sim.physics import PhysicsWorld

__all__ = ["SUPPORT_ID", "camera_sphere_pose", "resting_pose", "flip_from_below", "static_labels",
           "plane_obstacle", "swept_gripper", "hand_collides", "UnitSlice", "unit_slices", "list_units",
           "parse_unit_key", "object_entropy", "unit_salts", "run_unit"]

SUPPORT_ID = PLANE_SUPPORT_ID  # the SceneRecord.furniture_id of a tabletop scene: the plane z = 0
OBJECTS_STAGE = scene_simulation.OBJECTS_STAGE
GRASPS_STAGE = scene_simulation.GRASPS_STAGE


# ---------------------------------------------------------------- geometry (pure)
def resting_pose(T_plane_obj: np.ndarray) -> np.ndarray:
    """(4, 4) stable pose on the plane z = 0 -> T_world_obj with the COM above the origin."""
    T = np.array(T_plane_obj, dtype=np.float64)
    T[:2, 3] = 0.0
    return T


def camera_sphere_pose(cfg: CameraSphereConfig, rng: np.random.Generator, origin: np.ndarray | None = None
                       ) -> tuple[np.ndarray, tuple[float, float, float]]:
    """A camera on the sphere about ``origin`` (world, m; default (0, 0, 0)) looking at it.

    d ~ U(distance_m), θ ~ U(azimuth_deg), φ ~ U(inclination_deg) (φ from +z, redrawn below
    ``min_inclination_deg``, at most 100 times). Camera origin = origin + d·(sinφ cosθ,
    sinφ sinθ, cosφ). Returns (T_world_cam (4, 4), OpenCV frame with x parallel to the
    plane, and (d m, θ rad, φ rad)).
    """
    o = np.zeros(3) if origin is None else np.asarray(origin, dtype=np.float64)
    for _ in range(100):
        d = rng.uniform(*cfg.distance_m)
        theta = np.radians(rng.uniform(*cfg.azimuth_deg))
        phi = np.radians(rng.uniform(*cfg.inclination_deg))
        if np.degrees(phi) < cfg.min_inclination_deg:
            continue
        eye = o + d * np.array([np.sin(phi) * np.cos(theta), np.sin(phi) * np.sin(theta), np.cos(phi)])
        try:
            return look_at(eye, o), (float(d), float(theta), float(phi))
        except DegenerateView:
            continue
    raise DegenerateView(f"no camera pose with inclination >= {cfg.min_inclination_deg} deg in 100 draws")


def flip_from_below(T_world_tcp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Alg. 3.1 lines 7-9: a grasp approaching from below (β > 90°, i.e. its approach z has
    a positive world z component) is rotated by a further 180° about its x-axis.

    T_world_tcp (n, 4, 4). Returns (the flipped poses (n, 4, 4), flipped (n,) bool).
    The contacts (x-axis) are unchanged; afterwards β <= 90° for every grasp.
    """
    T = np.array(T_world_tcp, dtype=np.float64)
    flipped = T[:, 2, 2] > 0.0   # β = angle(z, world −z) > 90°  <=>  z · (+z) > 0
    T[flipped, :3, :3] = T[flipped, :3, :3] @ rotation_about_x(np.array([np.pi]))[0]
    return T, flipped


def plane_obstacle(half_size_m: float = 1.0, thickness_m: float = 0.05) -> Obstacle:
    """The support plane z = 0 as a solid slab [−h, h]² × [−thickness, 0] (world frame)."""
    h, t = half_size_m, thickness_m
    corners = np.array([[x, y, z] for x in (-h, h) for y in (-h, h) for z in (-t, 0.0)], dtype=np.float64)
    return obstacle_from_hulls([corners])


def swept_gripper(model: BoxGripper, distance_m: float) -> BoxGripper:
    """The volume the open gripper sweeps on its linear approach: every box extended by
    ``distance_m`` towards −z of the TCP frame (the boxes translate along their own z, so the
    swept volume of each box is exactly the longer box). TCP-frame boxes, m."""
    half = model.half_extents.copy()
    centers = model.centers.copy()
    half[:, 2] += 0.5 * distance_m
    centers[:, 2] -= 0.5 * distance_m
    objects = tuple(fcl.CollisionObject(fcl.Box(*(2.0 * h)), fcl.Transform()) for h in half)
    return BoxGripper(spec=model.spec, half_extents=half, centers=centers, objects=objects)


def hand_collides(hand: GripperModel, poses: np.ndarray, widths: np.ndarray, obstacle: Obstacle,
                  sweep_m: float = 0.0) -> np.ndarray:
    """(n, k) bool: does the open gripper at the grasp poses ``poses`` (n, k, 4, 4, world, m) of
    grasps of width ``widths`` (n,) (m) touch ``obstacle``, standing still (``sweep_m`` = 0) or
    swept along its approach from ``sweep_m`` back? A box preset is its fcl boxes
    (``swept_gripper``); a hand from its description its convex pieces, with its open TCP
    where it stands for each width (``GripperModel.T_tcp_open``)."""
    P = np.asarray(poses, dtype=np.float64)
    n, k = P.shape[:2]
    if hand.spec is not None:
        boxes = box_gripper(hand.spec)
        if sweep_m:
            boxes = swept_gripper(boxes, sweep_m)
        return poses_collide(boxes, P.reshape(-1, 4, 4), hand.max_opening_m, obstacle).reshape(n, k)
    T = P @ hand.T_tcp_open(np.minimum(widths, hand.max_opening_m))[:, None]
    shapes = convex_gripper(hand.open_pieces(sweep_m), hand.max_opening_m)
    return pieces_collide(shapes, T.reshape(-1, 4, 4), obstacle).reshape(n, k)


def _rotx4(omega: np.ndarray) -> np.ndarray:
    T = np.zeros(np.shape(omega) + (4, 4))
    T[..., :3, :3] = rotation_about_x(np.asarray(omega, dtype=np.float64))
    T[..., 3, 3] = 1.0
    return T


def static_labels(collides: np.ndarray, quality_ok: np.ndarray) -> np.ndarray:
    """Outcome codes of static labels (eq. 4.2 / Alg. 3.1 l. 10-14).

    collides (n, k) bool: the (open, or swept for VG-dset) gripper collides with object or
    plane at orientation k; quality_ok (n,) bool: ε_FC >= δ_FC (GP-net) or ε_Q >= δ_Q (VG-dset).
    Returns (n, k) uint8: POSE_COLLIDES where it collides, else SUCCESS if the quality
    passes, else FAILED_TO_GRASP. ϱ = (code == SUCCESS).
    """
    c = np.asarray(collides, dtype=bool)
    ok = np.broadcast_to(np.asarray(quality_ok, dtype=bool)[:, None], c.shape)
    return np.where(c, Outcome.POSE_COLLIDES, np.where(ok, Outcome.SUCCESS, Outcome.FAILED_TO_GRASP)).astype(np.uint8)


# ---------------------------------------------------------------- unit keys
@dataclass(frozen=True)
class UnitSlice:
    """What one unit of an object holds: the used stable poses ``slots`` (indices into
    ``pose_indices``, the k-th used pose) and, of each, the images ``first`` … ``stop - 1``."""

    suffix: str                # the key's last part: p<first slot> or p<slot>-<batch>
    slots: tuple[int, ...]
    first: int
    stop: int


def unit_slices(tt: TabletopConfig) -> list[UnitSlice]:
    """The units of one object, from the configuration alone (the object's poses are not known
    when units are listed): with p = ``images_per_pose`` <= n = ``images_per_unit``, units of
    m = n // p consecutive slots of all p images; otherwise ceil(p / n) batches of at most n
    images per slot. Every slot < ``max_stable_poses`` and image < p is in exactly one unit."""
    p, n, slots = tt.images_per_pose, tt.images_per_unit, tt.max_stable_poses
    if p <= n:
        m = n // p
        return [UnitSlice(f"p{s:02d}", tuple(range(s, min(s + m, slots))), 0, p) for s in range(0, slots, m)]
    return [UnitSlice(f"p{s:02d}-{b:02d}", (s,), i, min(i + n, p))
            for s in range(slots) for b, i in enumerate(range(0, p, n))]


def objects_of_split(config: HomegraspConfig, split: str) -> list[str]:
    return sorted(e.id for e in resolve_sets(config) if e.split() == split)


def list_units(config: HomegraspConfig) -> list[str]:
    """``<split>-<object id>-<slice suffix>`` for every configured object of the selected splits."""
    assert config.tabletop is not None
    slices = unit_slices(config.tabletop)
    return [f"{split}-{oid}-{sl.suffix}" for split in config.run.splits() for oid in objects_of_split(config, split)
            for sl in slices]


def parse_unit_key(config: HomegraspConfig, key: str) -> tuple[str, str, UnitSlice]:
    """(split, object id, slice) of a unit key; ``UnitRejected`` for a key this configuration does not list."""
    assert config.tabletop is not None
    split, _, rest = key.partition("-")
    for sl in unit_slices(config.tabletop):
        object_id = rest.removesuffix(f"-{sl.suffix}")
        if object_id != rest and object_id and split in config.run.splits():
            return split, object_id, sl
    raise UnitRejected(f"unit key {key!r} is not <split>-<object id>-<slice> of this configuration "
                       f"(e.g. {list_units(config)[:1]})")


def object_entropy(config: HomegraspConfig, stage: str, split: str, object_id: str) -> tuple[int, ...]:
    """The entropy all randomness of one object's tabletop scenes derives from: (master seed,
    stage, ``<split>-<object id>``), the same in every unit of the object."""
    return unit_entropy(config.run.seed, stage, f"{split}-{object_id}")


def _generator(entropy: tuple[int, ...], *words: int | str) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(derive_entropy(entropy, *words))))


# ---------------------------------------------------------------- one object
@dataclass
class _Object:
    record: ObjectRecord
    unit: Path
    table: GraspTable
    hulls: list[np.ndarray]
    quality: np.ndarray        # (n,) ε_FC (gpnet) or ε_Q (vgdset) of the used grasp rows
    quality_ok: np.ndarray     # (n,) bool


def _load_object(ctx: UnitContext, object_id: str, tt: TabletopConfig, entropy: tuple[int, ...]) -> _Object:
    """The object's record, grasp rows and label quality; ``entropy``: ``object_entropy``."""
    if object_id not in ctx.inputs.keys(OBJECTS_STAGE):
        raise UnitRejected(f"object {object_id} was not prepared (rejected or failed upstream)")
    if object_id not in ctx.inputs.keys(GRASPS_STAGE):
        raise UnitRejected(f"object {object_id} has no grasp table (rejected or failed upstream)")
    unit = ctx.inputs.unit_dir(OBJECTS_STAGE, object_id)
    rec = read_object(unit)
    full = read_grasps(ctx.inputs.unit_dir(GRASPS_STAGE, object_id))
    n = min(len(full.width), tt.max_grasps_per_object)
    table = dataclasses.replace(full, contacts=full.contacts[:n], width=full.width[:n], eps_fc=full.eps_fc[:n],
                                T_obj_tcp=full.T_obj_tcp[:n], collision_free=full.collision_free[:n])
    if tt.label == "gpnet":
        quality = np.asarray(table.eps_fc, dtype=np.float64)
        ok = quality >= ctx.config.grasps.fc_threshold
    else:
        info = _robust_quality.cache_info()
        quality = _robust_quality(unit_stamp(unit), unit_stamp(ctx.inputs.unit_dir(GRASPS_STAGE, object_id)), n,
                                  load_gripper(ctx.config.gripper, ctx.cache_dir).max_opening_m,
                                  ctx.config.grasps.robustness.model_dump_json(), tt.ferrari_canny.model_dump_json(),
                                  tuple(entropy))
        ok = quality >= tt.ferrari_canny.threshold
        if _robust_quality.cache_info().misses > info.misses:
            ctx.count("eps_q_evaluations", n * ctx.config.grasps.robustness.samples)
    return _Object(record=rec, unit=unit, table=table, hulls=read_hulls(unit), quality=quality, quality_ok=ok)


@lru_cache(maxsize=32)
def _robust_quality(object_stamp: tuple[str, int, int], grasps_stamp: tuple[str, int, int], n: int, opening_m: float,
                    robustness_json: str, ferrari_canny_json: str, entropy: tuple[int, ...]) -> np.ndarray:
    """(n,) ε_Q of the first n rows of an object's grasp table (``robust_ferrari_canny``, the
    generator of ``entropy``'s child "eps_q"), read-only. Every unit of an object computes the
    same values, so a worker process keeps them (keyed by the committed units' stamps,
    ``scene_simulation.unit_stamp``, and the configuration) and computes them once per object."""
    c = np.asarray(read_grasps(Path(grasps_stamp[0])).contacts[:n], dtype=np.float64)
    axes = c[:, 1] - c[:, 0]
    axes /= np.maximum(np.linalg.norm(axes, axis=1, keepdims=True), NORM_FLOOR)
    quality = robust_ferrari_canny(load_prepared_mesh(Path(object_stamp[0])), c.mean(axis=1), axes, opening_m,
                                   RobustnessNoise.model_validate_json(robustness_json),
                                   FerrariCannyConfig.model_validate_json(ferrari_canny_json),
                                   _generator(entropy, "eps_q"))
    quality = np.asarray(quality, dtype=np.float64)
    quality.flags.writeable = False
    return quality


def _gpnet_records(T0: np.ndarray, obj: _Object, codes: np.ndarray, T_world_cam: np.ndarray,
                   contacts_w: np.ndarray) -> GraspRecords:
    """One record per grasp for one camera: the median of the collision-free run whose
    approach is best aligned with the principal ray (thesis §4.3)."""
    omegas = orientation_angles(codes.shape[1])
    free_codes = np.where(codes == Outcome.POSE_COLLIDES, Outcome.POSE_COLLIDES, Outcome.SUCCESS)
    ray = T_world_cam[:3, 2]
    n = len(T0)
    orient = np.zeros(n, dtype=np.int64)
    run_index = np.zeros(n, dtype=np.int64)
    for j in range(n):
        runs = circular_success_runs(free_codes[j])
        if runs:
            z = np.array([(T0[j, :3, :3] @ rotation_about_x(np.array([omegas[o]]))[0])[:, 2] for _, o in runs])
            best = int(np.argmax(z @ ray))
            run_index[j], orient[j] = runs[best]
    T = T0 @ _rotx4(omegas[orient])
    success = codes[np.arange(n), orient] == Outcome.SUCCESS
    return GraspRecords(contacts=contacts_w, T_world_tcp=T, width=np.asarray(obj.table.width, dtype=np.float64),
                        success=success, eps_fc=np.asarray(obj.table.eps_fc, dtype=np.float64),
                        instance=np.zeros(n, dtype=np.int64), grasp_index=np.arange(n, dtype=np.int64),
                        run_index=np.where(success, run_index, 0), orientation_index=orient, outcomes=codes)


def _best_quality_per_pixel(records: GraspRecords, T_world_cam: np.ndarray, K: np.ndarray, shape: tuple[int, int],
                            quality: np.ndarray) -> np.ndarray:
    """GP-net's pixel rule (§4.3): among grasps whose visible contact lands on one pixel, a
    collision-free one beats a colliding one and then the highest ε_FC wins. Returns the
    record indices to keep (one per pixel; grasps outside the image are dropped)."""
    h, w = shape
    n = len(records)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    R = T_world_cam[:3, :3]
    c_cam = (records.contacts - T_world_cam[:3, 3]) @ R
    p = nearer_contact(c_cam)
    front = p[:, 2] > IN_FRONT_M
    uv = np.full((n, 2), -1, dtype=np.int64)
    uv[front] = np.round(project(p[front], K)).astype(np.int64)
    inside = front & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    idx = np.flatnonzero(inside)
    pix = uv[idx, 1] * w + uv[idx, 0]
    free = records.outcomes[idx, records.orientation_index[idx]] != Outcome.POSE_COLLIDES
    order = np.lexsort((np.arange(len(idx)), -quality[idx], ~free, pix))
    first = np.ones(len(idx), dtype=bool)
    first[1:] = pix[order][1:] != pix[order][:-1]
    return np.sort(idx[order[first]])


def _subset(records: GraspRecords, keep: np.ndarray) -> GraspRecords:
    return GraspRecords(**{f.name: getattr(records, f.name)[keep] for f in dataclasses.fields(GraspRecords)})


def tabletop_scene(ctx: UnitContext, obj: _Object, pose_index: int, split: str, object_seed: tuple[int, ...],
                   images: range, writer: GroupWriter) -> SceneOutput:
    """Stable pose ``pose_index`` of ``obj``: render its views ``images`` (of ``images_per_pose``)
    and label them. The image stacks go to the unit's shard ``writer`` image by image (the
    output's image lists stay empty); image i draws from its own generator (module docstring)."""
    cfg, tt = ctx.config.scenes, ctx.config.tabletop
    assert tt is not None
    scene_seed = derive_entropy(object_seed, pose_index)
    entropy = [int(w) for w in scene_seed]
    rec = obj.record
    T_world_obj = resting_pose(np.asarray(rec.stable_poses[pose_index].T_plane_obj))
    T_obj_tcp = np.asarray(obj.table.T_obj_tcp, dtype=np.float64)
    T0 = T_world_obj @ T_obj_tcp                                              # (n, 4, 4) at ω = 0
    contacts_w = np.asarray(obj.table.contacts, dtype=np.float64) @ T_world_obj[:3, :3].T + T_world_obj[:3, 3]
    n = len(T0)
    n_orient = ctx.config.grasps.orientations
    hand = load_gripper(ctx.config.gripper, ctx.cache_dir)
    widths = np.asarray(obj.table.width, dtype=np.float64)
    obstacle = merge_obstacles(obstacle_from_hulls(obj.hulls, T_world_obj), plane_obstacle())
    if tt.label == "gpnet" and n:
        poses = T0[:, None] @ _rotx4(orientation_angles(n_orient))[None]
        codes = static_labels(hand_collides(hand, poses, widths, obstacle), obj.quality_ok)
    K = intrinsics(cfg.render)
    out = SceneOutput(record=SceneRecord(scene_id="", split=split, furniture_id=SUPPORT_ID, seed_entropy=entropy,
                                         object_ids=[rec.id], n_objects_requested=1))
    n_flipped = 0
    with PhysicsWorld(renderer=cfg.render.renderer) as world:
        floor = world.load_floor()
        body = world.load_urdf(obj.unit / rec.files.urdf, T_world_obj, fixed=True)
        seg_of_body = {floor: SEG_FLOOR, body: SEG_FIRST_OBJECT}
        for i in images:
            rng = _generator(scene_seed, i)
            T_world_cam, _ = camera_sphere_pose(tt.camera, rng)
            depth, seg = render(world, T_world_cam, cfg.render, seg_of_body)
            noisy = kinect_noise(depth, cfg.noise, rng)
            if n == 0:
                records = GraspRecords(contacts=np.zeros((0, 2, 3)), T_world_tcp=np.zeros((0, 4, 4)),
                                       width=np.zeros(0), success=np.zeros(0, bool), eps_fc=np.zeros(0),
                                       instance=np.zeros(0, np.int64), grasp_index=np.zeros(0, np.int64),
                                       run_index=np.zeros(0, np.int64), orientation_index=np.zeros(0, np.int64),
                                       outcomes=np.zeros((0, n_orient), np.uint8))
            elif tt.label == "gpnet":
                records = _gpnet_records(T0, obj, codes, T_world_cam, contacts_w)
                records = _subset(records, _best_quality_per_pixel(records, T_world_cam, K, depth.shape,
                                                                   obj.quality))
            else:
                T, flipped = flip_from_below(T0 @ _rotx4(rng.uniform(0.0, 2.0 * np.pi, size=n)))
                n_flipped += int(flipped.sum())
                poses = T[:, None] @ _rotx4(orientation_angles(n_orient))[None]
                vcodes = static_labels(hand_collides(hand, poses, widths, obstacle, tt.approach_distance_m),
                                       obj.quality_ok)
                vcodes = np.where(vcodes == Outcome.POSE_COLLIDES, Outcome.APPROACH_COLLIDES, vcodes).astype(np.uint8)
                records = GraspRecords(contacts=contacts_w, T_world_tcp=T, width=np.asarray(obj.table.width),
                                       success=vcodes[:, 0] == Outcome.SUCCESS,
                                       eps_fc=np.asarray(obj.table.eps_fc, dtype=np.float64),
                                       instance=np.zeros(n, np.int64), grasp_index=np.arange(n, dtype=np.int64),
                                       run_index=np.zeros(n, np.int64), orientation_index=np.zeros(n, np.int64),
                                       outcomes=vcodes)
            vis = visible_grasps(records, T_world_cam, K, depth, noisy, np.array([body]), world, cfg.projection)
            writer.add_image(CLEAN, depth)
            writer.add_image(NOISY, noisy)
            writer.add_image(SEGMENTATION, seg)
            out.T_world_cam.append(T_world_cam)
            out.grasps.append(vis)
    notes = [f"stable pose {pose_index} (probability {rec.stable_poses[pose_index].probability:.4f})",
             f"label {tt.label}: {int(obj.quality_ok.sum())} of {n} grasps pass the quality threshold"]
    if len(images) != tt.images_per_pose:
        notes.append(f"images {images.start}-{images.stop - 1} of the pose's {tt.images_per_pose}")
    if tt.label == "vgdset":
        notes.append(f"flipped from below: {n_flipped} of {n * len(images)} grasp orientations")
    out.record = SceneRecord(scene_id=f"{rec.id}-pose{pose_index:02d}", split=split, furniture_id=SUPPORT_ID,
                             seed_entropy=entropy, object_ids=[rec.id], n_objects_requested=1, notes=notes)
    out.object_pose = T_world_obj[None]
    out.object_scale = np.ones(1)
    ctx.count("scenes", 1)
    ctx.count("images", len(images))
    ctx.count("visible_grasps", sum(len(g["uv"]) for g in out.grasps))
    ctx.count("flipped", n_flipped)
    return out


def pose_indices(record: ObjectRecord, tt: TabletopConfig) -> list[int]:
    """The stable poses used: probability >= ``min_pose_probability``, the first ``max_stable_poses``
    (records list them by decreasing probability)."""
    keep = [k for k, p in enumerate(record.stable_poses) if p.probability >= tt.min_pose_probability]
    return keep[: tt.max_stable_poses]


def unit_salts(config: HomegraspConfig) -> dict[str, str]:
    """Tabletop units carry the tabletop section and the grasps section in their fingerprint
    (the stage's config sections are the domestic ones)."""
    assert config.tabletop is not None
    text = config.tabletop.model_dump_json() + config.grasps.model_dump_json()
    return {k: text for k in list_units(config)}


def run_unit(ctx: UnitContext, selected: set[str] | None) -> None:
    """One tabletop unit ``<split>-<object id>-<slice>``: the object's used stable poses in the
    slice's slots (``unit_slices``), the slice's images of each, one shard. A unit whose slots
    hold no used pose of the object writes an empty shard (no scene, no image).

    selected: the object ids drawn by ``objects.select`` (None: it is not configured).
    """
    tt = ctx.config.tabletop
    assert tt is not None
    split, object_id, sl = parse_unit_key(ctx.config, ctx.key)
    if selected is not None and object_id not in selected:
        raise UnitRejected(f"object {object_id} was not drawn by objects.select")
    seed = object_entropy(ctx.config, ctx.stage, split, object_id)
    obj = _load_object(ctx, object_id, tt, seed)
    if obj.record.split != split:
        raise UnitRejected(f"object {object_id} belongs to split {obj.record.split}, not {split}")
    poses = pose_indices(obj.record, tt)
    if not poses:
        raise UnitRejected(f"object {object_id}: no stable pose with probability >= {tt.min_pose_probability}")
    cfg = ctx.config.scenes
    writer = shard_writer(ctx.out_dir, ctx.config.store)
    outputs = [tabletop_scene(ctx, obj, poses[k], split, seed, range(sl.first, sl.stop), writer)
               for k in sl.slots if k < len(poses)]
    arrays = shard_arrays(outputs, intrinsics(cfg.render), cfg.render.height, cfg.render.width,
                          streamed=bool(outputs))
    attrs = ShardAttrs(schema_version=SHARD_SCHEMA_VERSION, unit_key=ctx.key, scenes=[o.record for o in outputs],
                       image_width=cfg.render.width, image_height=cfg.render.height)
    write_shard(ctx.out_dir, arrays, attrs, ctx.config.store, writer)
