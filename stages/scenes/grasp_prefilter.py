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

Frames: everything in the world frame (z up, m); TCP poses are those of the *open* hand
(for a hand whose TCP moves with the opening, ``GripperModel.T_tcp_open`` turns a grasp
pose at width w into it; the box presets' TCP does not move). Gripper shapes come from
``stages.sim.gripper_model.GripperModel``: a box preset's boxes via
``stages.sim.gripper_collision.box_gripper``, a description's convex pieces via
``convex_gripper``. What follows about exactness holds for the boxes; a hand's convex pieces
meet every obstacle through GJK in pybullet too, and the tester treats them as unrounded
(``box_margin_m`` = 0: pybullet's own 1 mm margin on the hand's hulls is not modelled, so a
contact shallower than that may be judged differently by the prefilter and by physics).

Exactness with respect to pybullet (measured, pybullet 3.2.7): box against box
(gripper against furniture boxes or box-primitive objects) is exact, with sharp
corners. Against a mesh hull or the floor plane the contact goes through GJK with
margins: the gripper box is its *core* (half extents minus r_b = 1 mm) rounded by
r_b, a mesh hull is grown by r_m = 1 mm, the plane is exact. A physics collision is
a contact deeper than the tolerance t, i.e. ``distance(gripper core, obstacle) <
rounding + margin - t``. The prefilter evaluates exactly that: fcl boxes grown by
``margin - t`` find the candidates (a superset), the gripper's cores decide the
certain hits, and fcl distances settle the thin band between them.
"""

from __future__ import annotations

from dataclasses import dataclass

import fcl
import numpy as np

from homegrasp.schemas.gripper import GripperSpec, RobotGripperSpec
from homegrasp.schemas.outcomes import Outcome
from homegrasp.schemas.tolerances import MIN_BOX_EDGE_M
from homegrasp.stages.sim.gripper_collision import (
    BoxGripper,
    ConvexGripper,
    Obstacle,
    convex_gripper,
    obstacle_from_hulls,
    obstacle_from_mesh,
    posed_shapes_collide,
    shape_poses,
)
from homegrasp.stages.sim.gripper_model import GripperModel, box_corners, load_gripper
from homegrasp.stages.sim.scene_model import SettledScene

# Code of an orientation the prefilter could not decide (physics must run it).
UNDECIDED = 255
FLOOR_OWNER = -2
FURNITURE_OWNER = -1
_FLOOR_HALF = 50.0  # the floor as a 100 m x 100 m x 1 m box just below z = floor_z


@dataclass(frozen=True)
class SceneObstacles:
    """The scene as fcl obstacles, one per furniture box / mesh / floor / object.

    obstacles: fcl obstacles in the world frame; owner: (k,) int per obstacle,
    ``FLOOR_OWNER``, ``FURNITURE_OWNER`` or the object instance (>= 0); margin: (k,)
    float, how much pybullet grows that obstacle's shape (m); rounding: (k,) float, how
    much pybullet rounds the gripper's boxes against it (m; 0 for box-box pairs).
    """

    obstacles: tuple[Obstacle, ...]
    owner: np.ndarray
    margin: np.ndarray
    rounding: np.ndarray


def scene_obstacles(scene: SettledScene, T_world_obj: dict[int, np.ndarray] | None = None,
                    object_margin: dict[int, float] | None = None, box_margin_m: float = 0.0) -> SceneObstacles:
    """fcl obstacles of a settled scene.

    T_world_obj: optional {instance: (4, 4)} poses overriding ``PlacedObject.T_world_obj``
    (the tester passes the poses its physics world actually holds).
    object_margin: optional {instance: m} collision margin pybullet applies to the
    object's hulls (0 when absent: a box primitive, exact against the gripper's boxes).
    box_margin_m: pybullet's rounding of the gripper's boxes against meshes and the floor.
    """
    margins = object_margin or {}
    rows: list[tuple[Obstacle, int, float, float]] = []  # obstacle, owner, margin, gripper rounding
    floor = np.eye(4)
    floor[2, 3] = scene.floor_z - 0.5
    rows.append((obstacle_from_hulls([box_corners((2 * _FLOOR_HALF, 2 * _FLOOR_HALF, 1.0))], floor),
                 FLOOR_OWNER, 0.0, box_margin_m))  # the plane is exact, the gripper's boxes are rounded
    furn = scene.furniture
    for size, T in zip(np.asarray(furn.box_sizes, dtype=np.float64), np.asarray(furn.T_world_box)):
        rows.append((obstacle_from_hulls([box_corners(size)], T), FURNITURE_OWNER, 0.0, 0.0))  # box-box: exact
    if furn.mesh_vertices is not None and furn.mesh_faces is not None and len(furn.mesh_faces):
        rows.append((obstacle_from_mesh(furn.mesh_vertices, furn.mesh_faces), FURNITURE_OWNER,
                     margins.get(FURNITURE_OWNER, box_margin_m), box_margin_m))
    for obj in scene.objects:
        T = obj.T_world_obj if T_world_obj is None else T_world_obj.get(obj.instance, obj.T_world_obj)
        m = margins.get(obj.instance, 0.0)
        for hull in obj.hulls:  # one obstacle per hull: tighter bounds for the cheap pre-test
            rows.append((obstacle_from_hulls([hull], T), obj.instance, m, box_margin_m if m > 0.0 else 0.0))
    return SceneObstacles(tuple(r[0] for r in rows), np.array([r[1] for r in rows], dtype=np.int64),
                          np.array([r[2] for r in rows], dtype=np.float64),
                          np.array([r[3] for r in rows], dtype=np.float64))


def box_model(spec: GripperSpec, sizes: np.ndarray, centers: np.ndarray) -> BoxGripper:
    """A rigid set of three boxes in the TCP frame in the form ``poses_collide`` takes.

    sizes, centers: (3, 3) full extents and centres (m, TCP frame). Used with
    opening 0, slots 1 and 2 are not shifted, so any three boxes can be tested.
    """
    sizes = np.maximum(np.asarray(sizes, dtype=np.float64), MIN_BOX_EDGE_M)
    centers = np.asarray(centers, dtype=np.float64)
    objects = tuple(fcl.CollisionObject(fcl.Box(*s), fcl.Transform()) for s in sizes)
    return BoxGripper(spec=spec, half_extents=0.5 * sizes, centers=centers.copy(), objects=objects)


class PrefilterModels:
    """The fcl gripper shapes of the prefilter, built on demand per obstacle margin.

    Kinds (all in the TCP frame of the *open* hand; ``get(kind, grow)`` grows the nominal
    shapes by ``grow`` per side, negative = shrink):
    "pose":     palm + open fingers (pre-placed at max opening, used with opening 0);
    "approach": the same shapes extended backwards along -z by the pre-grasp distance;
    "palm":     the palm alone (other slots: specks at its centre, inside it);
    "closed":   palm + fingers at opening 0 (jaws shut on nothing);
    "closing":  the region the pads sweep when closing (between them, at max opening).

    A box preset (``model.spec``) gives its boxes (``BoxGripper``, exact against pybullet,
    module docstring). A hand from its description gives its convex pieces
    (``ConvexGripper``): "palm" are the pieces of the links that do not move with the
    opening, "closed" the pieces at the narrowest opening, "approach" each piece's hull with
    its copy ``pregrasp_distance_m`` back, "closing" the hull of the pads' contact patches at
    the widest, middle and narrowest opening (the curl of a linkage hand included). A piece
    grows by the Minkowski sum with a cube of half-edge ``grow`` (a superset of the rounded
    piece: candidates only) and shrinks towards its centre.
    """

    KINDS = ("pose", "approach", "palm", "closed", "closing")

    def __init__(self, model: GripperModel, pregrasp_distance_m: float, tolerance_m: float):
        self.model = model
        self.spec = model.spec
        self.pregrasp_distance_m = float(pregrasp_distance_m)
        self.tolerance_m = float(tolerance_m)
        self._cache: dict[tuple[str, float], BoxGripper | ConvexGripper] = {}
        self._pieces: dict[str, list[np.ndarray]] = {}

    def get(self, kind: str, grow: float = 0.0) -> BoxGripper | ConvexGripper:
        key = (kind, round(float(grow), 9))
        if key not in self._cache:
            if kind not in self.KINDS:
                raise ValueError(f"unknown prefilter shape {kind!r}; allowed: {self.KINDS}")
            self._cache[key] = self._build(kind, float(grow)) if self.spec is not None \
                else convex_gripper([grown(v, float(grow)) for v in self.pieces(kind)], self.model.max_opening_m)
        return self._cache[key]

    def pieces(self, kind: str) -> list[np.ndarray]:
        """The nominal convex pieces of ``kind`` (a hand from its description), (k, 3) each in the
        open hand's TCP frame."""
        if kind not in self._pieces:
            m, w = self.model, self.model.max_opening_m
            if kind == "pose":
                out = m.open_pieces()
            elif kind == "approach":
                out = m.open_pieces(self.pregrasp_distance_m)
            elif kind == "palm":
                fixed = set(m.fixed_links())
                out = [v for v, ln in zip(m.pieces(w), m.piece_links) if ln in fixed]
                if not out:
                    raise ValueError(f"{m.name}: every link moves with the opening; no palm to pre-test the lift")
            elif kind == "closed":
                out = m.pieces(m.min_opening_m, frame_opening_m=w)
            else:  # closing
                corners = []
                for wi in (w, 0.5 * (w + m.min_opening_m), m.min_opening_m):
                    bounds, _ = m.contact_patches(wi)
                    lo, hi = bounds[:, 0].min(axis=0), bounds[:, 1].max(axis=0)
                    lo[0], hi[0] = bounds[0, :, 0].max(), bounds[1, :, 0].min()  # between the pads' surfaces
                    box = box_corners(np.maximum(hi - lo, MIN_BOX_EDGE_M), 0.5 * (lo + hi))
                    corners.append(box - m.T_tcp_open(np.array([wi]))[0, :3, 3])
                out = [np.concatenate(corners)]
            self._pieces[kind] = out
        return self._pieces[kind]

    def _build(self, kind: str, grow: float) -> BoxGripper:
        spec = self.spec
        assert spec is not None
        speck = np.full(3, MIN_BOX_EDGE_M)
        if kind == "closing":
            pad = spec.finger_boxes()[0]
            gap = np.array([spec.max_opening_m, pad.size[1], pad.size[2]])
            centre = np.array([0.0, 0.0, pad.center[2]])
            return box_model(spec, np.stack([gap, speck, speck]), np.stack([centre] * 3))
        boxes = spec.boxes(opening_m=0.0) if kind == "closed" else spec.boxes()
        sizes = np.array([b.size for b in boxes]) + 2.0 * grow
        centers = np.array([b.center for b in boxes])
        if kind == "approach":
            sizes[:, 2] += self.pregrasp_distance_m
            centers[:, 2] -= 0.5 * self.pregrasp_distance_m
        elif kind == "palm":
            sizes = np.stack([sizes[0], speck, speck])
            centers = np.stack([centers[0]] * 3)
        return box_model(spec, sizes, centers)


def grown(vertices: np.ndarray, grow: float) -> np.ndarray:
    """(k', 3) vertices of a convex piece grown by ``grow`` (m) per side: the Minkowski sum with
    a cube of half-edge ``grow`` (contains the piece rounded by ``grow``); ``grow`` < 0 moves
    every vertex ``|grow|`` towards the piece's centre (inside the piece); 0 returns it."""
    v = np.asarray(vertices, dtype=np.float64)
    if grow > 0.0:
        return (v[:, None, :] + grow * _CUBE[None]).reshape(-1, 3)
    if grow < 0.0:
        c = 0.5 * (v.min(axis=0) + v.max(axis=0))
        d = v - c
        r = np.linalg.norm(d, axis=1, keepdims=True)
        return c + d * np.maximum(0.0, 1.0 + grow / np.maximum(r, MIN_BOX_EDGE_M))
    return v


_CUBE = box_corners((2.0, 2.0, 2.0))


def prefilter_models(gripper: GripperSpec | RobotGripperSpec | GripperModel, pregrasp_distance_m: float,
                     tolerance_m: float) -> PrefilterModels:
    """The prefilter's shapes of a hand (its model, or a ``gripper:`` config value)."""
    hand = gripper if isinstance(gripper, GripperModel) else load_gripper(gripper)
    return PrefilterModels(hand, pregrasp_distance_m, tolerance_m)


def _min_distance(model: BoxGripper | ConvexGripper, T: np.ndarray, obstacle: Obstacle) -> np.ndarray:
    """(m,) smallest fcl distance (m) between the model's shapes at poses T (m, 4, 4) and the obstacle."""
    poses = shape_poses(model, T)
    out = np.full(len(T), np.inf)
    request = fcl.DistanceRequest()
    for i in range(len(T)):
        for b, box in enumerate(model.objects):
            box.setTransform(fcl.Transform(poses[i, b, :3, :3], poses[i, b, :3, 3]))
            for part in obstacle.objects:
                out[i] = min(out[i], fcl.distance(box, part, request, fcl.DistanceResult()))
    return out


class _PosedShapes:
    """``shape_poses(shape, T)`` of each shape ``PrefilterModels.get`` hands out, computed on first
    use: a call tests the same poses ``T`` against every obstacle of the scene."""

    def __init__(self, T: np.ndarray):
        self.T = T
        self._poses: dict[int, np.ndarray] = {}  # id(shape) -> (m, S, 4, 4)

    def __call__(self, shape) -> np.ndarray:
        if id(shape) not in self._poses:
            self._poses[id(shape)] = shape_poses(shape, self.T)
        return self._poses[id(shape)]


def collides_with(models: PrefilterModels, kind: str, T_world_tcp: np.ndarray, scene: SceneObstacles,
                  owners: np.ndarray | None = None) -> np.ndarray:
    """Which poses put the ``kind`` shape into any obstacle (optionally only those of ``owners``)?

    T_world_tcp: (m, 4, 4) float64 TCP poses (world, m). Returns (m,) bool.
    """
    T = np.asarray(T_world_tcp, dtype=np.float64).reshape(-1, 4, 4)
    hit = np.zeros(len(T), dtype=bool)
    tol = models.tolerance_m
    shape_poses_of = _PosedShapes(T)
    for obstacle, who, margin, r_grip in zip(scene.obstacles, scene.owner, scene.margin, scene.rounding):
        if owners is not None and who not in owners:
            continue
        todo = np.flatnonzero(~hit)
        if len(todo) == 0:
            break
        threshold = r_grip + margin - tol  # collision iff distance(gripper cores, obstacle) < threshold
        grown_shape = models.get(kind, margin - tol)
        cand = todo[posed_shapes_collide(grown_shape, shape_poses_of(grown_shape)[todo], obstacle)]
        if len(cand) == 0 or threshold <= 0.0:
            hit[cand] = True
            continue
        core = models.get(kind, -r_grip)
        certain = posed_shapes_collide(core, shape_poses_of(core)[cand], obstacle)
        hit[cand[certain]] = True
        band = cand[~certain]
        if len(band):
            hit[band[_min_distance(core, T[band], obstacle) < threshold]] = True
    return hit


def lift_poses(T_world_tcp: np.ndarray, lift_distance_m: float, n_copies: int) -> np.ndarray:
    """(m, c, 4, 4) copies of the poses raised by (1..c)/c of the lift (world +z)."""
    T = np.asarray(T_world_tcp, dtype=np.float64).reshape(-1, 4, 4)
    heights = lift_distance_m * np.arange(1, n_copies + 1) / n_copies
    out = np.repeat(T[:, None], n_copies, axis=1)
    out[:, :, 2, 3] += heights[None, :]
    return out


def _lift_collides(models: PrefilterModels, kind: str, T: np.ndarray, scene: SceneObstacles,
                   lift_distance_m: float, owners: np.ndarray | None) -> np.ndarray:
    # Copies 1 cm apart (less than the palm's smallest side): the union lies inside the
    # swept volume, so a hit is a real collision; only thin slivers can be missed.
    n_copies = max(1, int(np.ceil(lift_distance_m / 0.01)))
    lifted = lift_poses(T, lift_distance_m, n_copies)
    hit = collides_with(models, kind, lifted.reshape(-1, 4, 4), scene, owners)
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
    pose = collides_with(models, "pose", T, scene)
    codes[pose] = Outcome.POSE_COLLIDES
    rest = np.flatnonzero(~pose)
    approach = collides_with(models, "approach", T[rest], scene)
    codes[rest[approach]] = Outcome.APPROACH_COLLIDES
    rest = rest[~approach]
    others = np.array([o for o in np.unique(scene.owner) if o != target], dtype=np.int64)
    retreat = _lift_collides(models, "palm", T[rest], scene, lift_distance_m, others)
    codes[rest[retreat]] = Outcome.RETREAT_COLLIDES
    return codes


def closed_lift_collides(models: PrefilterModels, T_world_tcp: np.ndarray, scene: SceneObstacles,
                         lift_distance_m: float) -> np.ndarray:
    """Would the gripper with shut jaws hit anything (the target included) when lifted?

    (m, 4, 4) TCP poses -> (m,) bool. Used to end a trial early when the jaws closed
    on nothing: only if this lift is clear is the outcome certainly ``failed_to_grasp``.
    """
    return _lift_collides(models, "closed", T_world_tcp, scene, lift_distance_m, None)


def closing_volume_owners(models: PrefilterModels, T_world_tcp: np.ndarray, scene: SceneObstacles) -> list[set[int]]:
    """Object instances reaching into the space between the open pads, per pose.

    (m, 4, 4) TCP poses -> list of m sets of instances (furniture/floor excluded).
    These bodies may be pushed by the closing fingers, so they must be dynamic.
    """
    T = np.asarray(T_world_tcp, dtype=np.float64).reshape(-1, 4, 4)
    out: list[set[int]] = [set() for _ in range(len(T))]
    shape_poses_of = _PosedShapes(T)
    for obstacle, who, margin in zip(scene.obstacles, scene.owner, scene.margin):
        if who < 0:
            continue
        shape = models.get("closing", margin)
        for i in np.flatnonzero(posed_shapes_collide(shape, shape_poses_of(shape), obstacle)):
            out[i].add(int(who))
    return out
