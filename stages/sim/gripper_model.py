"""One geometric model of a parallel-jaw gripper: its convex pieces in the TCP frame at any opening.

Two sources give the same model:

- ``GripperModel.from_spec(GripperSpec)``: the box presets (palm + two pads); the pieces
  are the spec's boxes (``GripperSpec.boxes(opening)``), vertex for vertex.
- ``GripperModel.from_description(RobotGripperSpec)``: a URDF / xacro robot description
  (``pipeline.io.robot_description``). Links, joints and collision geometry come from
  the file; the opening joints are driven to one value q and every ``<mimic>`` joint
  follows (``q_j = multiplier * q_source + offset``, chains allowed), since pybullet
  ignores ``<mimic>``; any other movable joint rests at 0 (clipped to its limits), and
  the driving range is where every driven joint stays within its own limits. Collision meshes become convex pieces: a convex mesh its hull, a
  concave one CoACD's decomposition (``stages.objects.convex_decomposition.decompose``,
  cached by content); boxes, cylinders and spheres their corners / polygon prisms /
  icospheres.

Frames (SPEC §1): the TCP frame has x = the closing axis (first pad to second), z = the
approach axis, y = z × x; the base frame is ``base_link``'s (the axes of RobotGripperSpec
are given in it). The opening is the gap between the pads' collision geometry along x.
The TCP origin is, at each opening, the midpoint between the pads' contact surfaces (the
pad vertices within ``PAD_SURFACE_TOL_M`` of each pad's innermost point): along z the
middle of those contact patches, or ``tcp_from_tip_m`` behind the pads' foremost point.
For prismatic fingers it stays put; a linkage (Robotiq 2F-85) carries it along z as the
hand closes: ``tcp_depth_m(opening)`` is that offset. ``pieces(opening, frame_opening_m)``
gives the hand at one opening in the TCP frame of another: a grasp labelled at width w
meets the open hand as ``pieces(max_opening_m, frame_opening_m=w)``.

Lengths in metres, angles in radians, poses (4, 4) float64 ``T_<to>_<from>``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError

from homegrasp.pipeline.io.meshes import read_mesh
from homegrasp.pipeline.io.robot_description import (
    CollisionGeometry,
    Joint,
    Link,
    RobotDescription,
    RobotDescriptionError,
    read_robot_description,
    resolve_description_path,
)
from homegrasp.pipeline.io.ros_packages import package_search_path
from homegrasp.pipeline.store import default_cache_dir
from homegrasp.schemas.config.objects import COACD_PROFILES, CoacdParams
from homegrasp.schemas.gripper import GripperSpec, RobotGripperSpec
from homegrasp.schemas.tolerances import (
    DIFFERENCE_STEP_SHARE,
    LIMIT_SLACK_M,
    MIN_OPENING_RANGE_M,
    OPENING_TOL_M,
    PAD_SURFACE_TOL_M,
    PERPENDICULAR_COS,
)
from homegrasp.stages.objects.convex_decomposition import decompose, is_convex

__all__ = ["GripperModel", "GripperModelError", "Piece", "box_corners", "load_gripper", "PAD_SURFACE_TOL_M"]

OPENING_SAMPLES = 65          # driving values sampled to prove the opening monotonic
AXIS_TOLERANCE_DEG = 10.0     # pad separation vs. the closing axis at the widest opening
CYLINDER_SEGMENTS = 32
SPHERE_SUBDIVISIONS = 2
TCP_TABLE_SAMPLES = 513       # driving values tabulated for the TCP offset and the opening of a measured q


class GripperModelError(ValueError):
    """A gripper description that does not make a parallel-jaw hand as configured."""


@dataclass(frozen=True)
class Piece:
    """One convex piece: the (k, 3) float64 vertices of its hull, in the frame of ``link``."""

    link: str
    vertices: np.ndarray


_CORNER_SIGNS = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T


def box_corners(size, center=None) -> np.ndarray:
    """(8, 3) corners of a box of full extents ``size`` (3,) centred at ``center`` (3,; default
    the origin), in the frame those are given in (m)."""
    corners = 0.5 * _CORNER_SIGNS * np.asarray(size, dtype=np.float64)
    return corners if center is None else np.asarray(center, dtype=np.float64) + corners


def _transform(T: np.ndarray, v: np.ndarray) -> np.ndarray:
    return v @ T[:3, :3].T + T[:3, 3]


def _motion(joint: Joint, value: float) -> np.ndarray:
    """(4, 4) the child's motion in the joint frame at joint value ``value``."""
    M = np.eye(4)
    if joint.type in ("revolute", "continuous"):
        M = trimesh.transformations.rotation_matrix(value, joint.axis)
    elif joint.type == "prismatic":
        M[:3, 3] = joint.axis * value
    return M


def _hull_vertices(v: np.ndarray) -> np.ndarray:
    try:
        return v[np.unique(ConvexHull(v).simplices)]
    except (QhullError, ValueError):
        raise GripperModelError(f"a collision piece of {len(v)} vertices is flat or degenerate") from None


def _primitive_vertices(geom: CollisionGeometry) -> np.ndarray:
    """Vertices (geometry frame) of a box / cylinder / sphere."""
    if geom.kind == "box":
        assert geom.size is not None
        return box_corners(geom.size, (0.0, 0.0, 0.0))
    if geom.kind == "cylinder":
        a = np.linspace(0.0, 2 * np.pi, CYLINDER_SEGMENTS, endpoint=False)
        ring = np.stack([geom.radius * np.cos(a), geom.radius * np.sin(a)], axis=1)
        return np.concatenate([np.column_stack([ring, np.full(len(a), z)]) for z in (-0.5 * geom.length, 0.5 * geom.length)])
    return np.asarray(trimesh.creation.icosphere(subdivisions=SPHERE_SUBDIVISIONS, radius=geom.radius).vertices)


def _mesh_pieces(geom: CollisionGeometry, link: str, coacd: CoacdParams, cache_dir: Path,
                 count: Callable[[str, float], None] | None) -> list[np.ndarray]:
    """Convex pieces (geometry frame, scaled) of a collision mesh: its hull if convex, else CoACD's."""
    assert geom.path is not None and geom.scale is not None
    try:
        mesh, _units = read_mesh(geom.path)
    except Exception as exc:  # any parser error of a third-party file
        raise GripperModelError(f"link {link!r}: cannot read collision mesh {geom.path.name}: {exc}") from None
    if len(mesh.faces) == 0:
        raise GripperModelError(f"link {link!r}: collision mesh {geom.path.name} has no triangles")
    mesh = trimesh.Trimesh(np.asarray(mesh.vertices) * geom.scale, np.asarray(mesh.faces), process=True)
    if is_convex(mesh):
        return [_hull_vertices(np.asarray(mesh.vertices, dtype=np.float64))]
    hulls = decompose(mesh, coacd, cache_dir, count)
    if not hulls:
        raise GripperModelError(f"link {link!r}: CoACD found no piece in {geom.path.name}")
    return hulls


class GripperModel:
    """A parallel-jaw hand: kinematics, convex pieces, pads and TCP (see the module docstring).

    Build it with ``from_spec`` or ``from_description``; the constructor takes a parsed
    description and already-made pieces (link frames).
    """

    def __init__(self, name: str, description: RobotDescription, pieces: list[Piece], pad_links: tuple[str, str],
                 opening_joints: tuple[str, ...], closing_axis, approach_axis, base_link: str | None = None,
                 tcp_from_tip_m: float | None = None, max_opening_m: float | None = None, max_force_n: float = 5.0,
                 fixed_tcp: bool = False, boxes: GripperSpec | None = None):
        self.name = name
        self.description = desc = description
        self.base_link = base_link or desc.root
        self.pad_links = tuple(pad_links)
        self.opening_joints = tuple(opening_joints)
        self.tcp_from_tip_m = tcp_from_tip_m
        self.max_force_n = float(max_force_n)
        self._fixed_tcp = fixed_tcp
        self._q_cache: dict[float, float] = {}
        self._boxes = boxes
        self._table: tuple[np.ndarray, np.ndarray] | None = None
        self._q_table: tuple[np.ndarray, np.ndarray] | None = None
        for ln in (self.base_link, *self.pad_links):
            if ln not in desc.links:
                raise GripperModelError(f"{name}: no such link {ln!r} in {desc.source.name} "
                                        f"(links: {sorted(desc.links)})")
        for pad in self.pad_links:
            if not any(p.link == pad for p in pieces):
                raise GripperModelError(f"{name}: pad link {pad!r} has no collision geometry")
        self.pieces_local = list(pieces)
        x = np.asarray(closing_axis, dtype=np.float64)
        z = np.asarray(approach_axis, dtype=np.float64)
        x, z = x / np.linalg.norm(x), z / np.linalg.norm(z)
        if abs(float(x @ z)) > PERPENDICULAR_COS:
            raise GripperModelError(f"{name}: closing_axis and approach_axis are not perpendicular")
        self.R_base_tcp = np.column_stack([x, np.cross(z, x), z])  # TCP axes in the base frame
        self._affine = self._joint_affine()
        self._base_fixed()
        self.q_lower, self.q_upper = self._driving_range()
        self._validate_opening(max_opening_m)
        self._validate_axes()

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_spec(cls, spec: GripperSpec) -> GripperModel:
        """The box preset as a model: palm (fixed) and two pads on prismatic joints along ∓x,
        q = opening / 2, TCP = the spec's TCP frame. ``pieces`` are ``spec.boxes(opening)``."""
        palm, f1, f2 = spec.boxes(opening_m=0.0)
        links = {"palm": (palm, None), "finger_1": (f1, -1.0), "finger_2": (f2, 1.0)}
        lks: dict[str, Link] = {}
        joints: dict[str, Joint] = {}
        pieces: list[Piece] = []
        for name, (box, sign) in links.items():
            geom = CollisionGeometry("box", np.eye(4), size=np.asarray(box.size, dtype=np.float64))
            lks[name] = Link(name, (geom,))
            pieces.append(Piece(name, box_corners(box.size, box.center)))
            if sign is not None:
                joints[f"{name}_joint"] = Joint(name=f"{name}_joint", type="prismatic", parent="palm", child=name,
                                                T_parent_joint=np.eye(4), axis=np.array([sign, 0.0, 0.0]),
                                                lower=0.0, upper=0.5 * spec.max_opening_m)
        desc = RobotDescription(name=spec.name, links=lks, joints=joints, root="palm", source=Path(f"{spec.name}.boxes"))
        model = cls(spec.name, desc, pieces, ("finger_1", "finger_2"), ("finger_1_joint", "finger_2_joint"),
                    (1.0, 0.0, 0.0), (0.0, 0.0, 1.0), tcp_from_tip_m=spec.tip_beyond_tcp_m,
                    max_force_n=spec.max_force_n, fixed_tcp=True, boxes=spec)
        model.max_opening_m = spec.max_opening_m  # the spec's number itself (the gap computed from the boxes rounds)
        return model

    @classmethod
    def from_description(cls, spec: RobotGripperSpec, cache_dir: Path | None = None,
                         coacd: CoacdParams | None = None, count: Callable[[str, float], None] | None = None,
                         environ: dict[str, str] | None = None) -> GripperModel:
        """Read ``spec.urdf`` (search path: ``spec.search_path``, ROS_PACKAGE_PATH, ...) and build the model.
        Concave collision meshes are decomposed with ``coacd`` (default: the fast profile) and
        cached in ``cache_dir`` (default: the homegrasp cache)."""
        search = package_search_path(spec.search_path, environ)
        desc = read_robot_description(resolve_description_path(spec.urdf, search), search, spec.xacro_args)
        return cls.from_parsed(spec, desc, cache_dir, coacd, count)

    @classmethod
    def from_parsed(cls, spec: RobotGripperSpec, desc: RobotDescription, cache_dir: Path | None = None,
                    coacd: CoacdParams | None = None, count: Callable[[str, float], None] | None = None
                    ) -> GripperModel:
        """The model of an already parsed description (``pipeline.io.robot_description.parse_urdf``)."""
        params = coacd or COACD_PROFILES["fast"]
        cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
        pieces: list[Piece] = []
        for link in desc.links.values():
            for geom in link.collisions:
                local = (_mesh_pieces(geom, link.name, params, cache, count) if geom.kind == "mesh"
                         else [_primitive_vertices(geom)])
                pieces += [Piece(link.name, _transform(geom.T_link_geom, v)) for v in local]
        if not pieces:
            raise GripperModelError(f"{spec.name}: {desc.source.name} has no collision geometry")
        return cls(spec.name, desc, pieces, spec.pad_links, spec.opening_joints, spec.closing_axis,
                   spec.approach_axis, spec.base_link, spec.tcp_from_tip_m, spec.max_opening_m, spec.max_force_n)

    # ------------------------------------------------------------------ kinematics
    def _joint_affine(self) -> dict[str, tuple[float, float]]:
        """{joint: (a, b)}: every movable joint's value is a * q + b in the driving value q."""
        joints = self.description.joints
        for jn in self.opening_joints:
            j = joints.get(jn)
            if j is None:
                raise GripperModelError(f"{self.name}: no such joint {jn!r} (joints: {sorted(joints)})")
            if j.type == "fixed":
                raise GripperModelError(f"{self.name}: opening joint {jn!r} is fixed")
            if j.mimic is not None:
                raise GripperModelError(f"{self.name}: opening joint {jn!r} mimics {j.mimic.joint!r}; "
                                        "name the joint it follows instead")
        out: dict[str, tuple[float, float]] = {jn: (1.0, 0.0) for jn in self.opening_joints}

        def resolve(name: str, seen: tuple[str, ...]) -> tuple[float, float]:
            if name in out:
                return out[name]
            j = joints[name]
            if j.mimic is None:
                lo = j.lower if j.lower is not None else 0.0
                hi = j.upper if j.upper is not None else 0.0
                out[name] = (0.0, float(np.clip(0.0, lo, hi)))  # a passive joint rests at 0 (within its limits)
                return out[name]
            if j.mimic.joint in seen:
                raise GripperModelError(f"{self.name}: mimic joints form a cycle: {' -> '.join(seen + (name,))}")
            a, b = resolve(j.mimic.joint, seen + (name,))
            out[name] = (j.mimic.multiplier * a, j.mimic.multiplier * b + j.mimic.offset)
            return out[name]

        for name, j in joints.items():
            if j.type != "fixed":
                resolve(name, ())
        return out

    def _base_fixed(self) -> None:
        moving = [j.name for j in self.description.chain(self.base_link) if j.type != "fixed" and self._affine[j.name][0] != 0]
        if moving:
            raise GripperModelError(f"{self.name}: base link {self.base_link!r} moves with the opening (joints {moving})")

    def _driving_range(self) -> tuple[float, float]:
        """[lo, hi] of q that keeps every joint driven by it within its limits."""
        lo, hi = -np.inf, np.inf
        for name, (a, b) in self._affine.items():
            j = self.description.joints[name]
            if a == 0 or j.lower is None or j.upper is None:
                continue
            q1, q2 = (j.lower - b) / a, (j.upper - b) / a
            lo, hi = max(lo, min(q1, q2)), min(hi, max(q1, q2))
        if not np.isfinite(lo) or not np.isfinite(hi):
            raise GripperModelError(f"{self.name}: the opening joints {self.opening_joints} have no limits")
        if hi - lo <= 0:
            raise GripperModelError(f"{self.name}: the joint limits leave the opening joints no range "
                                    f"(q in [{lo:.6g}, {hi:.6g}])")
        return float(lo), float(hi)

    @property
    def joint_affine(self) -> dict[str, tuple[float, float]]:
        """{joint: (a, b)}: every movable joint's value is a * q + b in the driving value q
        (a = 0: a passive joint resting at b; the opening joints (1, 0); mimics followed)."""
        return dict(self._affine)

    def joint_values(self, q: float) -> dict[str, float]:
        """{joint: value} of every movable joint at driving value ``q`` (rad or m), mimics followed."""
        return {name: a * q + b for name, (a, b) in self._affine.items()}

    def link_poses(self, q: float) -> dict[str, np.ndarray]:
        """{link: (4, 4) T_base_link} at driving value ``q``."""
        desc, values = self.description, self.joint_values(q)
        T_root: dict[str, np.ndarray] = {desc.root: np.eye(4)}
        by_parent: dict[str, list[Joint]] = {}
        for j in desc.joints.values():
            by_parent.setdefault(j.parent, []).append(j)
        stack = [desc.root]
        while stack:
            parent = stack.pop()
            for j in by_parent.get(parent, []):
                T_root[j.child] = T_root[parent] @ j.T_parent_joint @ _motion(j, values.get(j.name, 0.0))
                stack.append(j.child)
        T_base_root = np.linalg.inv(T_root[self.base_link])
        return {ln: T_base_root @ T for ln, T in T_root.items()}

    def _pad_vertices(self, q: float) -> tuple[np.ndarray, np.ndarray]:
        """Vertices of pad 0 and pad 1 at ``q`` in TCP axes (base origin), (k, 3) each."""
        poses = self.link_poses(q)
        out = []
        for pad in self.pad_links:
            v = np.concatenate([_transform(poses[p.link], p.vertices) for p in self.pieces_local if p.link == pad])
            out.append(v @ self.R_base_tcp)
        return out[0], out[1]

    def opening_at(self, q: float) -> float:
        """The gap (m) between the pads along the closing axis at driving value ``q`` (what a
        simulator's measured joint value means as an opening; negative where the pads overlap)."""
        v0, v1 = self._pad_vertices(q)
        return float(v1[:, 0].min() - v0[:, 0].max())

    # ------------------------------------------------------------------ validation
    def _validate_opening(self, cap: float | None) -> None:
        qs = np.linspace(self.q_lower, self.q_upper, OPENING_SAMPLES)
        w = np.array([self.opening_at(q) for q in qs])
        span = float(w.max() - w.min())
        if span < MIN_OPENING_RANGE_M:
            raise GripperModelError(f"{self.name}: the opening joints {self.opening_joints} do not close the jaws: "
                                    f"the gap between {self.pad_links} along the closing axis "
                                    f"{np.round(self.R_base_tcp[:, 0], 3).tolist()} changes by {span * 1e3:.3f} mm "
                                    "over their range")
        d = np.diff(w)
        if not (np.all(d > 0) or np.all(d < 0)):
            turn = int(np.flatnonzero(np.sign(d) != np.sign(d[0]))[0])
            raise GripperModelError(f"{self.name}: the opening is not monotonic in the opening joints "
                                    f"(it turns near q = {qs[turn + 1]:.4g}, opening {w[turn + 1] * 1e3:.2f} mm)")
        self._increasing = bool(d[0] > 0)
        if w.max() <= 0:
            raise GripperModelError(f"{self.name}: the pads {self.pad_links} overlap at every opening "
                                    f"(widest gap {w.max() * 1e3:.2f} mm along the closing axis): the closing axis must point from the "
                                    "first pad to the second (reverse closing_axis or swap pad_links)")
        self.mechanical_max_opening_m = float(w.max())
        self.min_opening_m = max(0.0, float(w.min()))
        if cap is not None and cap > self.mechanical_max_opening_m + LIMIT_SLACK_M:
            raise GripperModelError(f"{self.name}: max_opening_m {cap} is outside the joint limits "
                                    f"(widest opening {self.mechanical_max_opening_m:.6f} m)")
        self.max_opening_m = min(float(cap), self.mechanical_max_opening_m) if cap is not None \
            else self.mechanical_max_opening_m
        if self.max_opening_m <= self.min_opening_m:
            raise GripperModelError(f"{self.name}: max_opening_m {self.max_opening_m} is not above the "
                                    f"narrowest opening {self.min_opening_m:.6f} m")

    def _validate_axes(self) -> None:
        q = self.driving_value(self.max_opening_m)
        c0, c1 = (self._patch(v, side)[0] for v, side in zip(self._pad_vertices(q), (0, 1)))
        d = c1 - c0
        angle = float(np.degrees(np.arccos(np.clip(d[0] / np.linalg.norm(d), -1.0, 1.0))))
        if angle > AXIS_TOLERANCE_DEG:
            raise GripperModelError(f"{self.name}: closing_axis is inconsistent with the pads: from {self.pad_links[0]!r} "
                                    f"to {self.pad_links[1]!r} is {angle:.1f} deg off it (allowed {AXIS_TOLERANCE_DEG})")
        poses = self.link_poses(q)
        z_all = max(float((_transform(poses[p.link], p.vertices) @ self.R_base_tcp[:, 2]).max()) for p in self.pieces_local)
        z_pad = max(float(v[:, 2].max()) for v in self._pad_vertices(q))
        if z_pad < z_all - PAD_SURFACE_TOL_M:
            raise GripperModelError(f"{self.name}: approach_axis is inconsistent with the pads: the pads end "
                                    f"{(z_all - z_pad) * 1e3:.1f} mm behind the foremost part of the hand")

    # ------------------------------------------------------------------ opening <-> joints
    def driving_value(self, opening_m: float) -> float:
        """The driving value q (rad or m) at which the pads are ``opening_m`` apart (bisection
        over the joint limits; the opening is monotonic in q). Raises GripperModelError outside
        [min_opening_m, max_opening_m] (by more than LIMIT_SLACK_M: within it, the limit's q)."""
        w = float(opening_m)
        if not (self.min_opening_m - LIMIT_SLACK_M <= w <= self.max_opening_m + LIMIT_SLACK_M):
            raise GripperModelError(f"{self.name}: opening {w:.6f} m is outside the limits "
                                    f"[{self.min_opening_m:.6f}, {self.max_opening_m:.6f}] m")
        w = min(max(w, self.min_opening_m), self.max_opening_m)
        if w not in self._q_cache:
            if len(self._q_cache) > 4096:
                self._q_cache.clear()
            self._q_cache[w] = self._solve(w)
        return self._q_cache[w]

    def _solve(self, w: float) -> float:
        lo, hi = self.q_lower, self.q_upper  # opening(lo) < opening(hi) if increasing
        if not self._increasing:
            lo, hi = hi, lo
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            wm = self.opening_at(mid)
            if abs(wm - w) <= OPENING_TOL_M:
                return mid
            lo, hi = (mid, hi) if wm < w else (lo, mid)
        return 0.5 * (lo + hi)

    def joint_positions(self, opening_m: float) -> dict[str, float]:
        """{joint: value} of every movable joint at ``opening_m`` (what a simulator must set,
        mimic joints included)."""
        return self.joint_values(self.driving_value(opening_m))

    def opening_rate(self, opening_m: float) -> float:
        """|d opening / d q| at ``opening_m`` (m per rad or m per m; central difference)."""
        q = self.driving_value(opening_m)
        h = DIFFERENCE_STEP_SHARE * (self.q_upper - self.q_lower)
        lo, hi = max(self.q_lower, q - h), min(self.q_upper, q + h)
        return abs(self.opening_at(hi) - self.opening_at(lo)) / (hi - lo)

    def driving_effort(self, force_n: float, opening_m: float) -> float:
        """The effort (N m or N) per opening joint that squeezes with ``force_n`` at each pad at
        ``opening_m``: by virtual work on a rigid, frictionless linkage, n_joints * effort * dq
        = force * d opening, so effort = force * |d opening / d q| / n_joints. For the box
        presets (two joints, opening = 2 q) that is ``force_n`` itself."""
        return float(force_n) * self.opening_rate(opening_m) / len(self.opening_joints)

    # ------------------------------------------------------------------ pads and TCP
    def _patch(self, v: np.ndarray, side: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(centre, lo, hi) of a pad's contact patch, (3,) each in TCP axes: the vertices
        within PAD_SURFACE_TOL_M of the pad's innermost x (max for pad 0, min for pad 1)."""
        x = v[:, 0]
        sel = v[x >= x.max() - PAD_SURFACE_TOL_M] if side == 0 else v[x <= x.min() + PAD_SURFACE_TOL_M]
        lo, hi = sel.min(axis=0), sel.max(axis=0)
        centre = 0.5 * (lo + hi)
        centre[0] = x.max() if side == 0 else x.min()
        return centre, lo, hi

    def T_base_tcp(self, opening_m: float) -> np.ndarray:
        """(4, 4) the TCP frame at ``opening_m`` in the base frame."""
        T = np.eye(4)
        T[:3, :3] = self.R_base_tcp
        if self._fixed_tcp:
            return T
        T[:3, 3] = self._tcp_origin(self.driving_value(opening_m))
        return T

    def _tcp_origin(self, q: float) -> np.ndarray:
        """(3,) the TCP origin in the base frame at driving value ``q``."""
        v0, v1 = self._pad_vertices(q)
        origin = 0.5 * (self._patch(v0, 0)[0] + self._patch(v1, 1)[0])
        if self.tcp_from_tip_m is not None:
            origin[2] = max(v0[:, 2].max(), v1[:, 2].max()) - self.tcp_from_tip_m
        return self.R_base_tcp @ origin

    def tcp_depth_m(self, opening_m: float) -> float:
        """How far (m) the TCP at ``opening_m`` lies along the approach axis ahead of the TCP at
        ``max_opening_m`` (0 for prismatic fingers; a linkage hand's tips move as it closes)."""
        return float((self.T_base_tcp(opening_m)[:3, 3] - self.T_base_tcp(self.max_opening_m)[:3, 3])
                     @ self.R_base_tcp[:, 2])

    def contact_patches(self, opening_m: float) -> tuple[np.ndarray, np.ndarray]:
        """The pads' contact patches at ``opening_m`` as (2, 2, 3) [pad][lo, hi] bounds in the TCP
        frame at that opening, and their (2, 3) centres."""
        T_tcp_base = np.linalg.inv(self.T_base_tcp(opening_m))
        q = self.driving_value(opening_m)
        bounds, centres = [], []
        for side, v in enumerate(self._pad_vertices(q)):
            c, lo, hi = self._patch(v, side)
            to_tcp = np.vstack([lo, hi, c]) @ self.R_base_tcp.T
            t = _transform(T_tcp_base, to_tcp)
            bounds.append(t[:2])
            centres.append(t[2])
        return np.array(bounds), np.array(centres)

    # ------------------------------------------------------------------ pieces
    @property
    def piece_links(self) -> tuple[str, ...]:
        """The link of each piece, in the order of ``pieces``."""
        return tuple(p.link for p in self.pieces_local)

    def pieces(self, opening_m: float | None = None, frame_opening_m: float | None = None) -> list[np.ndarray]:
        """The hand's convex pieces at ``opening_m`` (default: ``max_opening_m``), each (k, 3)
        float64 vertices in the TCP frame at ``frame_opening_m`` (default: the same opening).

        Box presets: ``[corners(b) for b in spec.boxes(opening_m)]`` (palm, finger_1, finger_2)."""
        w = self.max_opening_m if opening_m is None else float(opening_m)
        self.driving_value(w)  # the range check, for both sources
        if self._boxes is not None:
            return [box_corners(b.size, b.center) for b in self._boxes.boxes(opening_m=w)]
        frame = w if frame_opening_m is None else float(frame_opening_m)
        T_tcp_base = np.linalg.inv(self.T_base_tcp(frame))
        poses = self.link_poses(self.driving_value(w))
        return [_transform(T_tcp_base @ poses[p.link], p.vertices) for p in self.pieces_local]

    # ------------------------------------------------------------------ what the stages use
    @property
    def spec(self) -> GripperSpec | None:
        """The box preset this model was made from (None for a robot description): a stage keeps
        its exact box path for it."""
        return self._boxes

    def fixed_links(self) -> tuple[str, ...]:
        """The links that do not move with the opening (palm, base, ...), in description order."""
        moving: set[str] = set()
        by_child = {j.child: j for j in self.description.joints.values()}
        for ln in self.description.links:
            link, chain = ln, []
            while link in by_child:
                chain.append(by_child[link])
                link = by_child[link].parent
            if any(j.type != "fixed" and self._affine[j.name][0] != 0 for j in chain):
                moving.add(ln)
        return tuple(ln for ln in self.description.links if ln not in moving)

    def _tcp_table(self) -> tuple[np.ndarray, np.ndarray]:
        """(openings (k,) increasing, TCP origins (k, 3) in the base frame): the TCP sampled
        densely over the driving range, for ``T_tcp_open`` (linear interpolation)."""
        if self._table is None:
            qs = np.linspace(self.q_lower, self.q_upper, TCP_TABLE_SAMPLES)
            w = self.opening_of(qs)
            origins = np.array([self._tcp_origin(q) for q in qs])
            order = np.argsort(w)
            self._table = (w[order], origins[order])
        return self._table

    def T_tcp_open(self, widths_m: np.ndarray) -> np.ndarray:
        """(n, 4, 4) the open hand's TCP frame (at ``max_opening_m``) in the TCP frame at each
        grasp width (n,) (m): a grasp pose T_world_tcp labelled at width w puts the open hand's
        TCP at ``T_world_tcp @ T_tcp_open(w)`` (the base does not move while the jaws close).
        A pure translation, the identity for a fixed TCP (prismatic fingers, box presets)."""
        w = np.clip(np.asarray(widths_m, dtype=np.float64).reshape(-1), self.min_opening_m, self.max_opening_m)
        out = np.repeat(np.eye(4)[None], len(w), axis=0)
        if self._fixed_tcp:
            return out
        ws, origins = self._tcp_table()
        o_w = np.stack([np.interp(w, ws, origins[:, i]) for i in range(3)], axis=1)      # (n, 3) base frame
        o_open = np.array([np.interp(self.max_opening_m, ws, origins[:, i]) for i in range(3)])
        out[:, :3, 3] = (o_open - o_w) @ self.R_base_tcp                                  # in TCP axes
        return out

    def open_pieces(self, sweep_m: float = 0.0) -> list[np.ndarray]:
        """The open hand's convex pieces (``pieces(max_opening_m)``, TCP frame), each joined with
        its copy ``sweep_m`` back along -z: the volume a piece sweeps on a linear approach of
        that length (the hull of a convex piece and its translate is that swept volume)."""
        pieces = self.pieces(self.max_opening_m)
        if sweep_m == 0.0:
            return pieces
        back = np.array([0.0, 0.0, float(sweep_m)])
        return [np.concatenate([v, v - back]) for v in pieces]

    def box_envelope(self) -> GripperSpec:
        """The box description that encloses this hand open: each pad the bounding box of its
        pieces at ``max_opening_m`` (TCP frame), the palm that of the links that do not move
        with the opening. For what reads a hand as boxes (a model-free proposer's finger
        columns); a box preset returns its own spec. Lengths in metres."""
        if self._boxes is not None:
            return self._boxes
        pieces, links = self.open_pieces(), self.piece_links
        pad = np.concatenate([v for v, ln in zip(pieces, links) if ln == self.pad_links[0]])
        fixed = set(self.fixed_links())
        palm_v = [v for v, ln in zip(pieces, links) if ln in fixed]
        palm = np.concatenate(palm_v) if palm_v else pad
        pad_size, palm_size = np.ptp(pad, axis=0), np.ptp(palm, axis=0)
        tip = float(pad[:, 2].max())
        return GripperSpec(name=f"{self.name}-envelope", max_opening_m=self.max_opening_m,
                           finger_thickness_m=float(pad_size[0]), finger_width_m=float(pad_size[1]),
                           finger_length_m=float(pad_size[2]), finger_depth_m=max(float(-pad[:, 2].min()), LIMIT_SLACK_M),
                           tip_beyond_tcp_m=max(tip, 0.0), tcp_offset_m=max(float(-palm[:, 2].max()), LIMIT_SLACK_M),
                           palm_size_m=(float(palm_size[0]), float(palm_size[1]), float(palm_size[2])),
                           max_force_n=self.max_force_n)

    def opening_of(self, q: np.ndarray | float) -> np.ndarray:
        """The opening (m) at driving values ``q`` (array or scalar), from the dense table
        (what a simulator's measured driving joint means, without solving the kinematics)."""
        if self._q_table is None:
            qs = np.linspace(self.q_lower, self.q_upper, TCP_TABLE_SAMPLES)
            self._q_table = (qs, np.array([self.opening_at(q) for q in qs]))
        qs, w = self._q_table
        return np.interp(q, qs, w)

    @property
    def closes_with_increasing_q(self) -> bool:
        """Whether the jaws close as the driving value grows."""
        return not self._increasing

    @classmethod
    def load(cls, gripper: GripperSpec | RobotGripperSpec, cache_dir: Path | None = None) -> GripperModel:
        """The model of a ``gripper:`` config value (``schemas.gripper.gripper_from_config``)."""
        if isinstance(gripper, GripperSpec):
            return cls.from_spec(gripper)
        try:
            return cls.from_description(gripper, cache_dir)
        except RobotDescriptionError as exc:
            raise GripperModelError(f"{gripper.name}: {exc}") from None


_LOADED: dict[str, GripperModel] = {}


def load_gripper(gripper: GripperSpec | RobotGripperSpec, cache_dir: Path | None = None) -> GripperModel:
    """``GripperModel.load`` kept per process (a worker reads a description once, whatever the
    number of units it runs); keyed by the config value's fields."""
    key = f"{type(gripper).__name__}:{gripper.model_dump_json()}"
    if key not in _LOADED:
        _LOADED[key] = GripperModel.load(gripper, cache_dir)
    return _LOADED[key]
