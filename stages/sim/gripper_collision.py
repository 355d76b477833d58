"""Collision checks of a parallel-jaw gripper's fcl shapes against an obstacle (python-fcl).

Two kinds of gripper shapes, both in the TCP frame (x closing axis, z approach), both made
from the one hand model ``stages.sim.gripper_model.GripperModel``:

- ``BoxGripper`` (``box_gripper(spec)``): the box presets' palm and two finger boxes
  (``schemas.gripper.GripperSpec``), fingers shifted per pose by the opening;
- ``ConvexGripper`` (``convex_gripper(pieces, opening_m)``): the convex pieces of any hand
  at one opening (``GripperModel.pieces``: a hand from its robot description; for a box
  preset they agree with the boxes).

An *obstacle* is a rigid set of fcl geometries expressed in one frame ("obs"): any
number of convex hulls (exact, solid: a gripper box entirely inside a hull
collides) and/or one triangle mesh (a BVH: only surface intersections are found,
so a box buried completely inside a closed mesh is *not* reported — use hulls
for solids).

Public API (stable; used by object grasp sampling, scene grasp testing and tabletop labels):

- ``box_gripper(spec) -> BoxGripper``, ``convex_gripper(pieces, opening_m) -> ConvexGripper``
- ``obstacle_from_hulls(hulls, T_obs_part=None) -> Obstacle``
- ``obstacle_from_mesh(vertices, faces, T_obs_part=None) -> Obstacle``
- ``merge_obstacles(*obstacles) -> Obstacle``
- ``poses_collide(boxes, T_obs_tcp, opening_m, obstacle) -> (n,) bool`` (boxes at an opening),
  ``pieces_collide(convex, T_obs_tcp, obstacle) -> (n,) bool``, and ``shapes_collide(either,
  T_obs_tcp, obstacle)`` / ``shape_poses(either, T_obs_tcp)`` for shapes as built

Python-fcl's per-call overhead dominates (~20 µs per box-vs-geometry test), so
``poses_collide`` first rejects poses whose gripper bounding sphere misses the
obstacle's bounding box, and only runs fcl on the rest.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import fcl
import numpy as np
from scipy.spatial import ConvexHull

from homegrasp.schemas.gripper import GripperSpec
from homegrasp.schemas.tolerances import SEPARATION_SLACK_M

__all__ = ["BoxGripper", "Obstacle", "box_gripper", "obstacle_from_hulls", "obstacle_from_mesh",
           "merge_obstacles", "poses_collide", "ConvexGripper", "convex_gripper", "pieces_collide",
           "piece_poses", "shape_poses", "shapes_collide"]


@dataclass(frozen=True)
class BoxGripper:
    """fcl boxes of one gripper. ``half_extents`` (3, 3) and ``centers`` (3, 3) are in the
    TCP frame for (palm, finger_1, finger_2); the finger centres are those at zero opening
    (their x is shifted by ±opening/2 per pose)."""

    spec: GripperSpec
    half_extents: np.ndarray   # (3, 3) float64, m
    centers: np.ndarray        # (3, 3) float64, m, TCP frame, finger x at opening 0
    objects: tuple[fcl.CollisionObject, ...]


@dataclass(frozen=True)
class Obstacle:
    """A rigid obstacle: fcl collision objects posed in the obstacle frame, plus its
    axis-aligned bounds ``lo``/``hi`` (3,) in that frame (m) for a cheap pre-test."""

    objects: tuple[fcl.CollisionObject, ...]
    lo: np.ndarray
    hi: np.ndarray
    part_lo: np.ndarray | None = None  # (P, 3) per-part bounds, same order as ``objects``
    part_hi: np.ndarray | None = None
    # per part, same order as ``objects``: its (f, 4) outward face planes (n, d) in the obstacle
    # frame, n·x + d <= 0 inside the convex part; None for a mesh part (no solid inside)
    part_planes: tuple[np.ndarray | None, ...] | None = None


def box_gripper(spec: GripperSpec) -> BoxGripper:
    """Build the fcl boxes (palm, finger_1, finger_2) of ``spec``."""
    palm, f1, f2 = spec.boxes(opening_m=0.0)
    boxes = (palm, f1, f2)
    half = np.array([b.size for b in boxes], dtype=np.float64) * 0.5
    centers = np.array([b.center for b in boxes], dtype=np.float64)
    objects = tuple(fcl.CollisionObject(fcl.Box(*b.size), fcl.Transform()) for b in boxes)
    return BoxGripper(spec=spec, half_extents=half, centers=centers, objects=objects)


def _pose(T: np.ndarray | None) -> fcl.Transform:
    if T is None:
        return fcl.Transform()
    T = np.asarray(T, dtype=np.float64)
    return fcl.Transform(T[:3, :3].copy(), T[:3, 3].copy())


def _transform_points(T: np.ndarray | None, points: np.ndarray) -> np.ndarray:
    if T is None:
        return points
    T = np.asarray(T, dtype=np.float64)
    return points @ T[:3, :3].T + T[:3, 3]


def _fcl_convex(v: np.ndarray) -> tuple[fcl.Convex, np.ndarray, np.ndarray]:
    """The fcl convex hull of the (k, 3) float64 points ``v``, its (h, 3) vertices and its (f, 4)
    outward face planes (n, d), n·x + d <= 0 inside."""
    hull = ConvexHull(v)
    used = np.unique(hull.simplices)
    remap = np.full(len(v), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    tris = remap[hull.simplices]
    faces = np.hstack([np.full((len(tris), 1), 3, dtype=np.int64), tris]).ravel()
    return fcl.Convex(v[used], len(tris), faces), v[used], hull.equations


def _transform_planes(T: np.ndarray | None, planes: np.ndarray) -> np.ndarray:
    """(f, 4) planes n·x + d of the part frame in the frame ``T`` (4, 4) maps the part into."""
    if T is None:
        return planes
    T = np.asarray(T, dtype=np.float64)
    n = planes[:, :3] @ T[:3, :3].T
    return np.concatenate([n, (planes[:, 3] - n @ T[:3, 3])[:, None]], axis=1)


def obstacle_from_hulls(hulls: Sequence[np.ndarray], T_obs_part: np.ndarray | None = None) -> Obstacle:
    """Obstacle from convex pieces.

    hulls:      sequence of (k_i, 3) float vertex arrays (m), each the vertex set of one
                convex piece in the part frame (their convex hull is used).
    T_obs_part: optional (4, 4) pose of the part frame in the obstacle frame.
    """
    objects = []
    all_pts = []
    planes = []
    for verts in hulls:
        v = np.ascontiguousarray(verts, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != 3 or len(v) < 4:
            raise ValueError(f"a hull needs (k>=4, 3) vertices, got {v.shape}")
        geom, used, eq = _fcl_convex(v)
        objects.append(fcl.CollisionObject(geom, _pose(T_obs_part)))
        all_pts.append(_transform_points(T_obs_part, used))
        planes.append(_transform_planes(T_obs_part, eq))
    if not objects:
        raise ValueError("obstacle_from_hulls needs at least one hull")
    pts = np.concatenate(all_pts)
    return Obstacle(objects=tuple(objects), lo=pts.min(axis=0), hi=pts.max(axis=0),
                    part_lo=np.array([p.min(axis=0) for p in all_pts]), part_hi=np.array([p.max(axis=0) for p in all_pts]),
                    part_planes=tuple(planes))


def obstacle_from_mesh(vertices: np.ndarray, faces: np.ndarray, T_obs_part: np.ndarray | None = None) -> Obstacle:
    """Obstacle from a triangle mesh (fcl BVH; surface intersections only).

    vertices: (V, 3) float (m) in the part frame; faces: (F, 3) int vertex indices;
    T_obs_part: optional (4, 4) pose of the part frame in the obstacle frame.
    """
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    if len(v) == 0 or len(f) == 0:
        raise ValueError("obstacle_from_mesh needs a non-empty mesh")
    bvh = fcl.BVHModel()
    bvh.beginModel(len(v), len(f))
    bvh.addSubModel(v, f)
    bvh.endModel()
    pts = _transform_points(T_obs_part, v)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    return Obstacle(objects=(fcl.CollisionObject(bvh, _pose(T_obs_part)),), lo=lo, hi=hi,
                    part_lo=lo[None], part_hi=hi[None], part_planes=(None,))


def merge_obstacles(*obstacles: Obstacle) -> Obstacle:
    """One obstacle made of all parts of ``obstacles`` (all in the same obstacle frame)."""
    if not obstacles:
        raise ValueError("merge_obstacles needs at least one obstacle")
    objects = tuple(o for ob in obstacles for o in ob.objects)
    lo = np.min([ob.lo for ob in obstacles], axis=0)
    hi = np.max([ob.hi for ob in obstacles], axis=0)
    part_lo = np.concatenate([ob.part_lo for ob in obstacles])
    part_hi = np.concatenate([ob.part_hi for ob in obstacles])
    planes = tuple(p for ob in obstacles for p in (ob.part_planes or (None,) * len(ob.objects)))
    return Obstacle(objects=objects, lo=lo, hi=hi, part_lo=part_lo, part_hi=part_hi, part_planes=planes)


def box_poses(gripper: BoxGripper, T_obs_tcp: np.ndarray, opening_m: np.ndarray) -> np.ndarray:
    """Poses of the three gripper boxes in the obstacle frame.

    T_obs_tcp: (n, 4, 4) float64 TCP poses in the obstacle frame; opening_m: (n,) float (m).
    Returns (n, 3, 4, 4) float64: [:, 0] palm, [:, 1] finger_1 (at -x), [:, 2] finger_2 (+x).
    """
    T = np.asarray(T_obs_tcp, dtype=np.float64)
    n = len(T)
    w = np.broadcast_to(np.asarray(opening_m, dtype=np.float64), (n,))
    centers = np.broadcast_to(gripper.centers, (n, 3, 3)).copy()
    centers[:, 1, 0] -= 0.5 * w
    centers[:, 2, 0] += 0.5 * w
    out = np.zeros((n, 3, 4, 4))
    out[:, :, :3, :3] = T[:, None, :3, :3]
    out[:, :, :3, 3] = np.einsum("nij,nbj->nbi", T[:, :3, :3], centers) + T[:, None, :3, 3]
    out[:, :, 3, 3] = 1.0
    return out


def poses_collide(gripper: BoxGripper, T_obs_tcp: np.ndarray, opening_m: np.ndarray | float,
                  obstacle: Obstacle) -> np.ndarray:
    """Does the gripper at each pose intersect the obstacle?

    gripper:   ``box_gripper(spec)``.
    T_obs_tcp: (n, 4, 4) float64 TCP poses in the obstacle frame (m).
    opening_m: (n,) float or scalar: distance between the finger pads (m); use
               ``spec.max_opening_m`` for the open gripper arriving at a grasp.
    obstacle:  ``obstacle_from_hulls`` / ``obstacle_from_mesh`` / ``merge_obstacles``.
    Returns (n,) bool, True where any gripper box touches or penetrates any part.
    """
    T = np.asarray(T_obs_tcp, dtype=np.float64).reshape(-1, 4, 4)
    poses = box_poses(gripper, T, opening_m)
    return _shapes_collide(gripper.objects, np.linalg.norm(gripper.half_extents, axis=1), poses, obstacle,
                           gripper.half_extents, solid_boxes=True)


def _boxes_separated(R: np.ndarray, centre: np.ndarray, half: np.ndarray, lo: np.ndarray,
                     hi: np.ndarray) -> np.ndarray:
    """(t,) bool: is the oriented box (rotation R (t, 3, 3), centre (t, 3), half extents (t, 3);
    obstacle frame, m) farther than ``SEPARATION_SLACK_M`` from the axis-aligned box [lo, hi]
    ((t, 3) each) along one of the six face normals? Then no shape inside the first box meets
    anything inside the second (separating axes; the nine edge-pair axes are not tried, so a
    False only means "may meet")."""
    a = 0.5 * (hi - lo)
    d = centre - 0.5 * (lo + hi)
    absR = np.abs(R)
    on_world = np.abs(d) > np.einsum("tij,tj->ti", absR, half) + a + SEPARATION_SLACK_M
    on_box = np.abs(np.einsum("tji,tj->ti", R, d)) > half + np.einsum("tji,tj->ti", absR, a) + SEPARATION_SLACK_M
    return on_world.any(axis=1) | on_box.any(axis=1)


_BOX_CORNERS = np.array([[i, j, k] for i in (-1.0, 1.0) for j in (-1.0, 1.0) for k in (-1.0, 1.0)])


def _box_against_faces(R: np.ndarray, centre: np.ndarray, half: np.ndarray,
                       part_planes: Sequence[np.ndarray | None], parts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The oriented boxes (R (t, 3, 3), centre (t, 3), half extents (t, 3); obstacle frame, m)
    against the face planes of convex parts ``part_planes[parts]`` (``Obstacle.part_planes``,
    parts (t,) int). Returns (inside, apart), (t,) bool each: a box corner deeper than
    ``SEPARATION_SLACK_M`` inside the part (the solid box and the part overlap: fcl reports
    them colliding), or every corner farther than that outside one face plane (the plane
    separates the box, and whatever lies in it, from the part: fcl finds them apart). A mesh
    part (no solid inside) is neither. One product of the corners with each part's planes."""
    t = len(R)
    inside = np.zeros(t, dtype=bool)
    apart = np.zeros(t, dtype=bool)
    corners = (_BOX_CORNERS[None] * half[:, None, :]) @ R.transpose(0, 2, 1) + centre[:, None, :]  # (t, 8, 3)
    order = np.argsort(parts, kind="stable")
    part_of, first = np.unique(parts[order], return_index=True)
    for p, a, b in zip(part_of.tolist(), first.tolist(), [*first[1:].tolist(), t]):
        planes = part_planes[p]
        if planes is None:  # a mesh part
            continue
        normals_t, offsets = np.ascontiguousarray(planes[:, :3].T), planes[:, 3]
        rows = order[a:b]
        for s in range(0, len(rows), 512):  # blocks bound the (m·8, K) array
            block = rows[s:s + 512]
            depth = (corners[block].reshape(-1, 3) @ normals_t + offsets).reshape(len(block), 8, len(offsets))
            inside[block] = (depth.max(axis=2) < -SEPARATION_SLACK_M).any(axis=1)
            apart[block] = (depth.min(axis=1) > SEPARATION_SLACK_M).any(axis=1)
    return inside, apart


def _shapes_collide(objects: Sequence[fcl.CollisionObject], radius: np.ndarray, poses: np.ndarray,
                    obstacle: Obstacle, half_extents: np.ndarray | None = None,
                    solid_boxes: bool = False) -> np.ndarray:
    """(n,) bool: does any of the gripper's shapes (``objects``, each centred on its own origin
    with bounding radius ``radius`` (S,) and, when given, inside the box of ``half_extents``
    (S, 3) about it) posed at ``poses`` (n, S, 4, 4, obstacle frame) touch any part of
    ``obstacle``? ``solid_boxes``: the shapes are those boxes (a ``BoxGripper``). The pre-tests
    only skip pairs fcl would find apart, or decide pairs fcl would find colliding, so the
    answers are fcl's."""
    n = len(poses)
    # Bounding-sphere pre-test per shape: shapes whose sphere misses the obstacle AABB
    # cannot collide, which skips fcl for most poses far from the obstacle.
    centre = poses[:, :, :3, 3]                                                   # (n, S, 3)
    gap = np.maximum(0.0, np.maximum(obstacle.lo - centre, centre - obstacle.hi))
    near = np.linalg.norm(gap, axis=-1) <= radius                                 # (n, S)
    part_lo = obstacle.part_lo if obstacle.part_lo is not None else np.broadcast_to(obstacle.lo, (len(obstacle.objects), 3))
    part_hi = obstacle.part_hi if obstacle.part_hi is not None else np.broadcast_to(obstacle.hi, (len(obstacle.objects), 3))
    hit = np.zeros(n, dtype=bool)
    request = fcl.CollisionRequest()
    poses_near = np.flatnonzero(near.any(axis=1))
    for start in range(0, len(poses_near), 512):  # blocks of poses bound the (m, S, P, 3) arrays
        block = poses_near[start:start + 512]
        # the same sphere test per part, so fcl only sees parts the shape may reach
        c = centre[block][:, :, None, :]                                          # (m, S, 1, 3)
        gap_p = np.maximum(0.0, np.maximum(part_lo[None, None] - c, c - part_hi[None, None]))
        near_p = np.linalg.norm(gap_p, axis=-1) <= radius[None, :, None]          # (m, S, P)
        pairs = np.nonzero(near_p)                                                # by pose, shape, part
        if half_extents is not None and len(pairs[0]):
            # the shape's box against the part's box, oriented: most sphere-passing pairs are apart
            at, bs, ps = block[pairs[0]], pairs[1], pairs[2]
            T_ab = poses[at, bs]
            apart = _boxes_separated(T_ab[:, :3, :3], T_ab[:, :3, 3], half_extents[bs], part_lo[ps], part_hi[ps])
            pairs = tuple(a[~apart] for a in pairs)
            if obstacle.part_planes is not None and len(pairs[0]):
                # the box against the convex part's own faces: a face plane with the whole box
                # outside it separates them; with solid boxes, a corner well inside the part is a
                # collision without asking fcl
                at, bs, ps = block[pairs[0]], pairs[1], pairs[2]
                T_ab = poses[at, bs]
                inside, apart = _box_against_faces(T_ab[:, :3, :3], T_ab[:, :3, 3], half_extents[bs],
                                                   obstacle.part_planes, ps)
                if solid_boxes:
                    hit[at[inside]] = True
                pairs = tuple(a[~apart] for a in pairs)
        posed = None
        for j, b, p in zip(*(a.tolist() for a in pairs)):
            i = int(block[j])
            if hit[i]:
                continue
            if posed != (i, b):
                objects[b].setTransform(fcl.Transform(poses[i, b, :3, :3], poses[i, b, :3, 3]))
                posed = (i, b)
            if fcl.collide(objects[b], obstacle.objects[p], request, fcl.CollisionResult()):
                hit[i] = True
    return hit


@dataclass(frozen=True)
class ConvexGripper:
    """fcl convex pieces of a gripper at one opening (``stages.sim.gripper_model.GripperModel.pieces``).
    ``centers`` (S, 3): each piece's bounding-box centre in the TCP frame (m); each fcl object
    holds its piece's vertices relative to that centre; ``radius`` (S,) its bounding sphere."""

    opening_m: float
    centers: np.ndarray
    radius: np.ndarray
    objects: tuple[fcl.CollisionObject, ...]
    half_extents: np.ndarray | None = None  # (S, 3) each piece's largest |coordinate| about its centre (m)


def convex_gripper(pieces: Sequence[np.ndarray], opening_m: float) -> ConvexGripper:
    """fcl shapes of convex pieces: (k_i, 3) vertex arrays in the TCP frame (m), the hand at ``opening_m``."""
    centers, radius, half, objects = [], [], [], []
    for verts in pieces:
        v = np.ascontiguousarray(verts, dtype=np.float64)
        c = 0.5 * (v.min(axis=0) + v.max(axis=0))
        geom, used, _ = _fcl_convex(v - c)
        objects.append(fcl.CollisionObject(geom, fcl.Transform()))
        centers.append(c)
        radius.append(float(np.linalg.norm(used, axis=1).max()))
        half.append(np.abs(used).max(axis=0))
    return ConvexGripper(opening_m=float(opening_m), centers=np.array(centers), radius=np.array(radius),
                         objects=tuple(objects), half_extents=np.array(half))


def piece_poses(gripper: ConvexGripper, T_obs_tcp: np.ndarray) -> np.ndarray:
    """(n, S, 4, 4) poses (obstacle frame) of the fcl objects of ``gripper`` for the TCP poses
    ``T_obs_tcp`` (n, 4, 4)."""
    T = np.asarray(T_obs_tcp, dtype=np.float64).reshape(-1, 4, 4)
    n, S = len(T), len(gripper.objects)
    poses = np.zeros((n, S, 4, 4))
    poses[:, :, :3, :3] = T[:, None, :3, :3]
    poses[:, :, :3, 3] = np.einsum("nij,sj->nsi", T[:, :3, :3], gripper.centers) + T[:, None, :3, 3]
    poses[:, :, 3, 3] = 1.0
    return poses


def pieces_collide(gripper: ConvexGripper, T_obs_tcp: np.ndarray, obstacle: Obstacle) -> np.ndarray:
    """``poses_collide`` for convex pieces: (n,) bool, True where any piece of ``gripper``
    (``convex_gripper``) at the TCP poses ``T_obs_tcp`` (n, 4, 4, obstacle frame, m)
    touches or penetrates any part of ``obstacle``."""
    return _shapes_collide(gripper.objects, gripper.radius, piece_poses(gripper, T_obs_tcp), obstacle,
                           gripper.half_extents)


def shape_poses(gripper: BoxGripper | ConvexGripper, T_obs_tcp: np.ndarray) -> np.ndarray:
    """(n, S, 4, 4) poses of a gripper's fcl shapes as built (a BoxGripper at opening 0, its
    boxes where they were placed; a ConvexGripper at its opening) for TCP poses (n, 4, 4)."""
    if isinstance(gripper, BoxGripper):
        return box_poses(gripper, np.asarray(T_obs_tcp, dtype=np.float64).reshape(-1, 4, 4), 0.0)
    return piece_poses(gripper, T_obs_tcp)


def shapes_collide(gripper: BoxGripper | ConvexGripper, T_obs_tcp: np.ndarray, obstacle: Obstacle) -> np.ndarray:
    """(n,) bool: does the gripper's fcl shapes as built (``shape_poses``) at the TCP poses
    ``T_obs_tcp`` (n, 4, 4) touch ``obstacle``? (``poses_collide`` at opening 0 for boxes.)"""
    if isinstance(gripper, BoxGripper):
        return poses_collide(gripper, T_obs_tcp, 0.0, obstacle)
    return pieces_collide(gripper, T_obs_tcp, obstacle)


def posed_shapes_collide(gripper: BoxGripper | ConvexGripper, poses: np.ndarray, obstacle: Obstacle) -> np.ndarray:
    """``shapes_collide`` from the gripper's shape poses (``shape_poses(gripper, T)``, (n, S, 4, 4)),
    for a caller that tests the same poses against many obstacles and computes them once.
    Every pose's shapes are placed row by row, so a subset of the rows gives the same answers."""
    radius = np.linalg.norm(gripper.half_extents, axis=1) if isinstance(gripper, BoxGripper) else gripper.radius
    return _shapes_collide(gripper.objects, radius, np.asarray(poses, dtype=np.float64).reshape(-1, len(radius), 4, 4),
                           obstacle, gripper.half_extents, solid_boxes=isinstance(gripper, BoxGripper))
