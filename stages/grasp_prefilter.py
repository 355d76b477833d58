"""Geometric prefilter of the grasp test (python-fcl): outcomes decided without physics.

Before any body moves, a trial's first two checks are pure geometry: the open
gripper at the grasp pose (``pose_collides``) and the open gripper swept along
its approach from the pre-grasp pose (``approach_collides``). Both are tested
here exactly, against the furniture boxes (and mesh, if any), the floor, every
other object's hulls and the target's own hulls (all at their settled poses):
the approach sweep of a box along its own z-axis is again a box, so the swept
volume needs no approximation.

The retreat (vertical lift by ``lift_distance_m``) is only pre-tested with the
palm, whose shape does not depend on how far the fingers closed: a union of
palm copies along the lift, which lies inside the true swept volume, so a hit
is a certain ``retreat_collides`` (given the pose and approach are clear). What
the fingers meet during the lift is left to physics.

Frames: everything in the world frame (z up, m). Gripper boxes come from
``schemas.gripper.GripperSpec`` via ``stages.gripper_collision``; they are shrunk
by ``shrink_m`` per side so that a geometric hit means the same as a physics
contact penetrating deeper than the trial's contact tolerance.
"""

from __future__ import annotations

from dataclasses import dataclass

import fcl
import numpy as np

from schemas.gripper import GripperSpec
from schemas.outcomes import Outcome
from stages.gripper_collision import (GripperModel, Obstacle, gripper_model, obstacle_from_hulls,
                                      obstacle_from_mesh, poses_collide)
from stages.scene_model import SettledScene

# Code of an orientation the prefilter could not decide (physics must run it).
UNDECIDED = 255
FLOOR_OWNER = -2
FURNITURE_OWNER = -1
_FLOOR_HALF = 50.0  # the floor as a 100 m x 100 m x 1 m box just below z = floor_z


@dataclass(frozen=True)
class SceneObstacles:
    """The scene as fcl obstacles, one per furniture box / mesh / floor / object.

    obstacles: fcl obstacles in the world frame; owner: (k,) int per obstacle,
    ``FLOOR_OWNER``, ``FURNITURE_OWNER`` or the object instance (>= 0).
    """

    obstacles: tuple[Obstacle, ...]
    owner: np.ndarray


def _box_corners(size: np.ndarray) -> np.ndarray:
    """(8, 3) corners of a box of full extents ``size`` centred at the origin."""
    signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T
    return 0.5 * signs * np.asarray(size, dtype=np.float64)


def scene_obstacles(scene: SettledScene, T_world_obj: dict[int, np.ndarray] | None = None) -> SceneObstacles:
    """fcl obstacles of a settled scene.

    T_world_obj: optional {instance: (4, 4)} poses overriding ``PlacedObject.T_world_obj``
    (the tester passes the poses its physics world actually holds).
    """
    obstacles: list[Obstacle] = []
    owner: list[int] = []
    floor = np.eye(4)
    floor[2, 3] = scene.floor_z - 0.5
    obstacles.append(obstacle_from_hulls([_box_corners((2 * _FLOOR_HALF, 2 * _FLOOR_HALF, 1.0))], floor))
    owner.append(FLOOR_OWNER)
    furn = scene.furniture
    for size, T in zip(np.asarray(furn.box_sizes, dtype=np.float64), np.asarray(furn.T_world_box)):
        obstacles.append(obstacle_from_hulls([_box_corners(size)], T))
        owner.append(FURNITURE_OWNER)
    if furn.mesh_vertices is not None and furn.mesh_faces is not None and len(furn.mesh_faces):
        obstacles.append(obstacle_from_mesh(furn.mesh_vertices, furn.mesh_faces))
        owner.append(FURNITURE_OWNER)
    for obj in scene.objects:
        T = obj.T_world_obj if T_world_obj is None else T_world_obj.get(obj.instance, obj.T_world_obj)
        for hull in obj.hulls:  # one obstacle per hull: tighter bounds for the cheap pre-test
            obstacles.append(obstacle_from_hulls([hull], T))
            owner.append(obj.instance)
    return SceneObstacles(tuple(obstacles), np.asarray(owner, dtype=np.int64))


def box_model(spec: GripperSpec, sizes: np.ndarray, centers: np.ndarray) -> GripperModel:
    """A rigid set of three boxes in the TCP frame in the form ``poses_collide`` takes.

    sizes, centers: (3, 3) full extents and centres (m, TCP frame). Used with
    opening 0, slots 1 and 2 are not shifted, so any three boxes can be tested.
    """
    sizes = np.maximum(np.asarray(sizes, dtype=np.float64), 1e-6)
    centers = np.asarray(centers, dtype=np.float64)
    objects = tuple(fcl.CollisionObject(fcl.Box(*s), fcl.Transform()) for s in sizes)
    return GripperModel(spec=spec, half_extents=0.5 * sizes, centers=centers.copy(), objects=objects)


@dataclass(frozen=True)
class PrefilterModels:
    """The fcl gripper shapes of the prefilter (built once per tester).

    pose:      palm + open fingers (slots at opening 0: fingers pre-placed at max opening).
    approach:  the same boxes extended backwards along -z by the pre-grasp distance.
    palm:      the palm alone (other slots: specks at its centre, inside it).
    closed:    palm + fingers at opening 0 (jaws shut on nothing).
    closing:   the region the pads sweep when closing (between them, at max opening).
    """

    pose: GripperModel
    approach: GripperModel
    palm: GripperModel
    closed: GripperModel
    closing: GripperModel


def prefilter_models(spec: GripperSpec, pregrasp_distance_m: float, shrink_m: float) -> PrefilterModels:
    open_boxes = spec.boxes()
    sizes = np.array([b.size for b in open_boxes]) - 2.0 * shrink_m
    centers = np.array([b.center for b in open_boxes])
    swept_sizes = sizes.copy()
    swept_sizes[:, 2] += pregrasp_distance_m
    swept_centers = centers.copy()
    swept_centers[:, 2] -= 0.5 * pregrasp_distance_m
    speck = np.full(3, 1e-6)
    palm_sizes = np.stack([sizes[0], speck, speck])
    palm_centers = np.stack([centers[0], centers[0], centers[0]])
    closed = spec.boxes(opening_m=0.0)
    closed_sizes = np.array([b.size for b in closed]) - 2.0 * shrink_m
    closed_centers = np.array([b.center for b in closed])
    pad = open_boxes[1]
    gap = np.array([[spec.max_opening_m, pad.size[1], pad.size[2]]])
    closing_sizes = np.concatenate([gap, [speck, speck]])
    closing_centers = np.array([[0.0, 0.0, pad.center[2]]] * 3)
    return PrefilterModels(pose=box_model(spec, sizes, centers),
                           approach=box_model(spec, swept_sizes, swept_centers),
                           palm=box_model(spec, palm_sizes, palm_centers),
                           closed=box_model(spec, closed_sizes, closed_centers),
                           closing=box_model(spec, closing_sizes, closing_centers))


def collides_with(model: GripperModel, T_world_tcp: np.ndarray, scene: SceneObstacles,
                  owners: np.ndarray | None = None) -> np.ndarray:
    """Which poses put ``model`` into any obstacle (optionally only those of ``owners``)?

    T_world_tcp: (m, 4, 4) float64 TCP poses (world, m). Returns (m,) bool.
    """
    T = np.asarray(T_world_tcp, dtype=np.float64).reshape(-1, 4, 4)
    hit = np.zeros(len(T), dtype=bool)
    for obstacle, who in zip(scene.obstacles, scene.owner):
        if owners is not None and who not in owners:
            continue
        todo = np.flatnonzero(~hit)
        if len(todo) == 0:
            break
        hit[todo] |= poses_collide(model, T[todo], 0.0, obstacle)
    return hit


def lift_poses(T_world_tcp: np.ndarray, lift_distance_m: float, n_copies: int) -> np.ndarray:
    """(m, c, 4, 4) copies of the poses raised by (1..c)/c of the lift (world +z)."""
    T = np.asarray(T_world_tcp, dtype=np.float64).reshape(-1, 4, 4)
    heights = lift_distance_m * np.arange(1, n_copies + 1) / n_copies
    out = np.repeat(T[:, None], n_copies, axis=1)
    out[:, :, 2, 3] += heights[None, :]
    return out


def _lift_collides(model: GripperModel, T: np.ndarray, scene: SceneObstacles, lift_distance_m: float,
                   owners: np.ndarray | None) -> np.ndarray:
    # Copies 1 cm apart (less than the palm's smallest side): the union lies inside the
    # swept volume, so a hit is a real collision; only thin slivers can be missed.
    n_copies = max(1, int(np.ceil(lift_distance_m / 0.01)))
    lifted = lift_poses(T, lift_distance_m, n_copies)
    hit = collides_with(model, lifted.reshape(-1, 4, 4), scene, owners)
    return hit.reshape(len(T), n_copies).any(axis=1)


def prefilter_outcomes(models: PrefilterModels, T_world_tcp: np.ndarray, scene: SceneObstacles,
                       target: int, lift_distance_m: float) -> np.ndarray:
    """Outcome codes the geometry alone decides.

    T_world_tcp: (m, 4, 4) float64 TCP poses of the tested orientations (world, m);
    target: the grasped instance (its own hulls count for pose and approach, not for
    the palm's lift, which carries the target along).
    Returns (m,) uint8: ``POSE_COLLIDES``, ``APPROACH_COLLIDES``, ``RETREAT_COLLIDES`` or
    ``UNDECIDED`` (255: physics has to run the trial).
    """
    T = np.asarray(T_world_tcp, dtype=np.float64).reshape(-1, 4, 4)
    codes = np.full(len(T), UNDECIDED, dtype=np.uint8)
    pose = collides_with(models.pose, T, scene)
    codes[pose] = Outcome.POSE_COLLIDES
    rest = np.flatnonzero(~pose)
    approach = collides_with(models.approach, T[rest], scene)
    codes[rest[approach]] = Outcome.APPROACH_COLLIDES
    rest = rest[~approach]
    others = np.array([o for o in np.unique(scene.owner) if o != target], dtype=np.int64)
    retreat = _lift_collides(models.palm, T[rest], scene, lift_distance_m, others)
    codes[rest[retreat]] = Outcome.RETREAT_COLLIDES
    return codes


def closed_lift_collides(models: PrefilterModels, T_world_tcp: np.ndarray, scene: SceneObstacles,
                         lift_distance_m: float) -> np.ndarray:
    """Would the gripper with shut jaws hit anything (the target included) when lifted?

    (m, 4, 4) TCP poses -> (m,) bool. Used to end a trial early when the jaws closed
    on nothing: only if this lift is clear is the outcome certainly ``failed_to_grasp``.
    """
    return _lift_collides(models.closed, T_world_tcp, scene, lift_distance_m, None)


def closing_volume_owners(models: PrefilterModels, T_world_tcp: np.ndarray, scene: SceneObstacles) -> list[set[int]]:
    """Object instances reaching into the space between the open pads, per pose.

    (m, 4, 4) TCP poses -> list of m sets of instances (furniture/floor excluded).
    These bodies may be pushed by the closing fingers, so they must be dynamic.
    """
    T = np.asarray(T_world_tcp, dtype=np.float64).reshape(-1, 4, 4)
    out: list[set[int]] = [set() for _ in range(len(T))]
    for obstacle, who in zip(scene.obstacles, scene.owner):
        if who < 0:
            continue
        for i in np.flatnonzero(poses_collide(models.closing, T, 0.0, obstacle)):
            out[i].add(int(who))
    return out
