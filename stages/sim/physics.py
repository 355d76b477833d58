"""A small pybullet world wrapper: the only place that talks to the engine's tuples.

The world owns its own ``BulletClient(DIRECT)`` (several worlds may live in one
process), silences pybullet's C-level prints by redirecting file descriptors, and
converts at the boundary: poses go in and out as 4×4 ``T_world_link`` matrices
(wxyz conventions of ``schemas.conventions``; pybullet's xyzw stays in here).

Frames: world z up, floor plane z = 0, gravity -9.81 m/s². Every pose this wrapper
takes or returns is ``T_world_link``: the pose of the base *link* frame, the frame the
URDF's meshes (and our hulls and grasp tables) are written in. pybullet itself speaks
about the base's *inertial* frame in ``getBasePositionAndOrientation`` /
``resetBasePositionAndOrientation``; with ``URDF_USE_INERTIA_FROM_FILE`` and an inertia
tensor with off-diagonal terms that frame is rotated onto the principal axes (pybullet
duck: 35.6°), and a URDF ``<inertial><origin>`` shifts it. The conversion happens here
and only here (``schemas.conventions`` documents the choice):

    T_world_link = T_world_inertial · T_link_inertial⁻¹,
    T_link_inertial = getDynamicsInfo(body, -1)[3:5]   (already times globalScaling).

Measured with pybullet 3.2.7 (tests/test_physics_frames.py): ``loadURDF``'s
basePosition/Orientation is the link pose; the local inertial offset is scaled by
``globalScaling``; with ``useFixedBase`` the principal-axes rotation is not applied
(the URDF's inertial origin still is); ``getMeshData`` returns collision vertices in
the inertial frame. Velocities are those of the centre of mass.
"""

from __future__ import annotations

import contextlib
import functools
import importlib.util
import os
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from homegrasp.schemas.conventions import (
    GRAVITY,
    invert_transform,
    make_transform,
    matrix_to_quat,
    wxyz_to_xyzw,
    xyzw_quat_to_matrix,
)
from homegrasp.schemas.tolerances import ROUNDING_SLACK


class PhysicsError(RuntimeError):
    """pybullet refused an operation (e.g. a URDF that fails to load)."""


@contextlib.contextmanager
def silenced_c_output() -> Iterator[None]:
    """Redirect the process's fd 1 and 2 to /dev/null (pybullet prints from C, not Python)."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


with silenced_c_output():  # pybullet prints its build time from C on import
    import pybullet
    import pybullet_data
    from pybullet_utils.bullet_client import BulletClient


def pose_to_matrix(pos, quat_xyzw) -> np.ndarray:
    """pybullet (position, xyzw quaternion) -> (4, 4) float64 transform."""
    return make_transform(xyzw_quat_to_matrix(quat_xyzw), np.asarray(pos, dtype=np.float64))


def matrix_to_pose(T: np.ndarray) -> tuple[list[float], list[float]]:
    """(4, 4) transform -> pybullet (position list, xyzw quaternion list)."""
    T = np.asarray(T, dtype=np.float64)
    q = wxyz_to_xyzw(matrix_to_quat(T[:3, :3]))
    return T[:3, 3].tolist(), q.tolist()


def rotations_to_quats(R: np.ndarray) -> list[list[float]]:
    """(m, 3, 3) rotations -> m pybullet xyzw quaternion lists, each the numbers ``matrix_to_pose``
    gives for that rotation (``matrix_to_quat`` of a stack converts each matrix as it converts
    it alone), in one call (~50 µs saved per matrix)."""
    R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    return wxyz_to_xyzw(matrix_to_quat(R)).tolist() if len(R) else []


class Contacts:
    """The contact rows of one body A after the last step or collision detection
    (``getContactPoints(bodyA=a)``), kept as pybullet returns them and read only here.

    Row layout (pybullet 3.2): flag, bodyA, bodyB, linkA, linkB, posA, posB, normalB,
    distance (m, negative = penetration), normalForce, ... Not decoded into arrays: the
    grasp trials query them every step.
    """

    __slots__ = ("_rows",)

    def __init__(self, rows: Sequence[tuple]) -> None:
        self._rows = rows

    def bodies_within(self, distance: float) -> set[int]:
        """The other bodies (bodyB) of the rows closer than ``distance`` (m)."""
        return {r[2] for r in self._rows if r[8] < distance}

    def links_within(self, distance: float) -> set[tuple[int, int]]:
        """(link of body A, other body) of the rows closer than ``distance`` (m); link -1 is the base."""
        return {(r[3], r[2]) for r in self._rows if r[8] < distance}

    def any_within(self, distance: float, other_than: int) -> bool:
        """Is any body but ``other_than`` closer than ``distance`` (m)? (``bodies_within(distance)
        - {other_than}`` is not empty; stops at the first such row.)"""
        for r in self._rows:
            if r[8] < distance and r[2] != other_than:
                return True
        return False

    def bodies_within_both(self, near: float, deep: float) -> tuple[set[int], set[int]]:
        """(``bodies_within(near)``, ``bodies_within(deep)``) in one pass over the rows (a grasp
        trial's lift asks for both every step)."""
        a: set[int] = set()
        b: set[int] = set()
        for r in self._rows:
            d = r[8]
            if d < near:
                a.add(r[2])
            if d < deep:
                b.add(r[2])
        return a, b

    def links_within_both(self, near: float, deep: float) -> tuple[set[tuple[int, int]], set[tuple[int, int]]]:
        """(``links_within(near)``, ``links_within(deep)``) in one pass over the rows."""
        a: set[tuple[int, int]] = set()
        b: set[tuple[int, int]] = set()
        for r in self._rows:
            d = r[8]
            if d < near:
                a.add((r[3], r[2]))
            if d < deep:
                b.add((r[3], r[2]))
        return a, b


class BoundCalls:
    """The engine calls of a loop that runs every physics step (the grasp trials), bound once
    to one world's client (``BulletClient`` builds a new ``functools.partial`` on every
    attribute access), their rows decoded here. ``PhysicsWorld.step`` is the bulk stepping
    of everything else (drops, settling)."""

    __slots__ = ("_step", "_detect", "_contacts", "_joint_states")

    def __init__(self, client_id: int) -> None:
        self._step = functools.partial(pybullet.stepSimulation, physicsClientId=client_id)
        self._detect = functools.partial(pybullet.performCollisionDetection, physicsClientId=client_id)
        self._contacts = functools.partial(pybullet.getContactPoints, physicsClientId=client_id)
        self._joint_states = functools.partial(pybullet.getJointStates, physicsClientId=client_id)

    def step(self) -> None:
        """One physics step."""
        self._step()

    def detect_collisions(self) -> None:
        """Recompute the contacts of the current poses without stepping (after a teleport)."""
        self._detect()

    def contacts(self, body: int) -> Contacts:
        """The contact rows of ``body`` as body A (after the last step or collision detection)."""
        return Contacts(self._contacts(bodyA=body))

    def joint_states(self, body: int, joints: list[int]) -> list[tuple[float, float]]:
        """(position, velocity) of each of ``joints`` of ``body`` (m and m/s for a prismatic joint)."""
        return [(row[0], row[1]) for row in self._joint_states(body, joints)]


class PhysicsWorld:
    """One pybullet DIRECT world. Use as a context manager (disconnects on exit).

    time_step_s:       physics step (s); the default 1/240 s is pybullet's and SPEC's 240 Hz.
    renderer:          "tiny" (TinyRenderer) or "egl" (EGL plugin, loaded before any body;
                       falls back to TinyRenderer when it does not load, see ``renderer_in_use``).
    solver_iterations: the constraint solver's iterations (None: pybullet's default).
    constraint_erp:    error reduction of joints and constraints, not contacts (None:
                       pybullet's 0.2).
    sorted_pairs:      solve contact pairs in a sorted order (``deterministicOverlappingPairs``)
                       instead of the order the broadphase's pair cache created them in, so a
                       trial restored from a saved state does not depend on what ran before it.
    ``calls`` are the per-step calls of tight loops (``BoundCalls``).
    """

    def __init__(self, time_step_s: float = 1.0 / 240.0, renderer: str = "tiny",
                 solver_iterations: int | None = None, constraint_erp: float | None = None,
                 sorted_pairs: bool = False):
        self.time_step_s = float(time_step_s)
        with silenced_c_output():
            self.client = BulletClient(connection_mode=pybullet.DIRECT)
        self._egl_plugin: int | None = None
        self.renderer_in_use = "tiny"
        if renderer == "egl":
            self._egl_plugin = self._load_egl()
            self.renderer_in_use = "egl" if self._egl_plugin is not None else "tiny"
        self.client.setGravity(*GRAVITY)
        self.client.setTimeStep(self.time_step_s)
        if solver_iterations is not None:
            self.client.setPhysicsEngineParameter(numSolverIterations=int(solver_iterations))
        if constraint_erp is not None:
            self.client.setPhysicsEngineParameter(erp=float(constraint_erp))
        if sorted_pairs:
            self.client.setPhysicsEngineParameter(deterministicOverlappingPairs=1)
        self._states: set[int] = set()
        self._frames: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # body -> (T_link_inertial, inverse)
        self.calls = BoundCalls(self.client._client)

    # -- lifecycle -----------------------------------------------------------------
    def _load_egl(self) -> int | None:
        """Load the EGL renderer plugin; None when it is unavailable (no EGL, no GPU/Mesa)."""
        spec = importlib.util.find_spec("eglRenderer")
        if spec is None or spec.origin is None:
            return None
        with silenced_c_output():
            plugin = self.client.loadPlugin(spec.origin, "_eglRendererPlugin")
        return plugin if plugin >= 0 else None

    def close(self) -> None:
        if getattr(self, "client", None) is None:
            return
        with silenced_c_output():
            for sid in list(self._states):
                self.client.removeState(sid)
            self._states.clear()
            if self._egl_plugin is not None:
                self.client.unloadPlugin(self._egl_plugin)
            self.client.disconnect()
        self.client = None

    @property
    def is_open(self) -> bool:
        """Still connected (``close`` not called yet)."""
        return self.client is not None

    def __enter__(self) -> PhysicsWorld:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- loading ---------------------------------------------------------------------
    def load_floor(self, lateral_friction: float = 1.0) -> int:
        """The floor plane z = 0 (pybullet_data's plane.urdf), static."""
        with silenced_c_output():
            body = self.client.loadURDF(str(Path(pybullet_data.getDataPath()) / "plane.urdf"), useFixedBase=True)
        self.set_friction(body, lateral_friction)
        return body

    def load_urdf(self, urdf_path: str | Path, T_world_link: np.ndarray | None = None, scale: float = 1.0,
                  fixed: bool = False) -> int:
        """Load a URDF with its base link frame at ``T_world_link`` (4×4, world; pybullet's
        loadURDF takes the link pose), scaled by ``scale``; raises PhysicsError on failure."""
        T = np.eye(4) if T_world_link is None else T_world_link
        pos, orn = matrix_to_pose(T)
        flags = pybullet.URDF_USE_INERTIA_FROM_FILE
        try:
            with silenced_c_output():
                body = self.client.loadURDF(str(urdf_path), pos, orn, useFixedBase=fixed,
                                            globalScaling=float(scale), flags=flags)
        except pybullet.error as exc:
            raise PhysicsError(f"cannot load URDF {Path(urdf_path).name}: {exc}") from None
        if body < 0:
            raise PhysicsError(f"cannot load URDF {Path(urdf_path).name}")
        self._frames.pop(body, None)
        return body

    def load_object(self, urdf_path: str | Path, T_world_obj: np.ndarray, scale: float,
                    lateral_friction: float = 1.0, rolling_friction: float = 0.001,
                    spinning_friction: float = 0.001) -> int:
        """A dynamic object with its object (link) frame at ``T_world_obj``, SPEC §2 friction.

        pybullet's globalScaling scales the geometry only; the mass (×s³) and the inertia
        (×s⁵) of the scaled instance are set here, so a scaled instance is a uniformly
        scaled solid of the same density.
        """
        body = self.load_urdf(urdf_path, T_world_obj, scale=scale, fixed=False)
        info = self.client.getDynamicsInfo(body, -1)
        s = float(scale)
        # Mass and inertia together: pybullet recomputes the inertia when only the mass changes.
        self.client.changeDynamics(body, -1, mass=float(info[0]) * s**3,
                                   localInertiaDiagonal=[float(v) * s**5 for v in info[2]])
        self._frames.pop(body, None)
        self.set_friction(body, lateral_friction, rolling_friction, spinning_friction)
        return body

    def remove_body(self, body: int) -> None:
        self.client.removeBody(body)
        self._frames.pop(body, None)

    # -- dynamics --------------------------------------------------------------------
    def set_friction(self, body: int, lateral: float, rolling: float | None = None,
                     spinning: float | None = None, link: int = -1) -> None:
        """Set friction in calls of their own (pybullet 3.2.7 drops friction passed with damping)."""
        self.client.changeDynamics(body, link, lateralFriction=float(lateral))
        if rolling is not None:
            self.client.changeDynamics(body, link, rollingFriction=float(rolling))
        if spinning is not None:
            self.client.changeDynamics(body, link, spinningFriction=float(spinning))

    def friction(self, body: int, link: int = -1) -> tuple[float, float, float]:
        """(lateral, rolling, spinning) friction as pybullet holds them."""
        info = self.client.getDynamicsInfo(body, link)
        return float(info[1]), float(info[6]), float(info[7])

    def mass(self, body: int, link: int = -1) -> float:
        return float(self.client.getDynamicsInfo(body, link)[0])

    def has_mesh_shape(self, body: int, link: int = -1) -> bool:
        """Does any collision shape of the link come from a mesh (pybullet grows those by a margin)?"""
        # Row layout: body, link, geometryType, dimensions, filename, localPos, localOrn.
        return any(int(row[2]) == pybullet.GEOM_MESH for row in self.client.getCollisionShapeData(body, link))

    def step(self, n: int = 1) -> None:
        for _ in range(int(n)):
            self.client.stepSimulation()

    def steps_for(self, seconds: float) -> int:
        """Number of physics steps covering ``seconds`` of simulated time."""
        return int(np.ceil(seconds / self.time_step_s - ROUNDING_SLACK))

    # -- state -----------------------------------------------------------------------
    def link_inertial(self, body: int) -> np.ndarray:
        """(4, 4) T_link_inertial: pybullet's base inertial frame in the base link frame
        (scaled with the body; identity when the two coincide)."""
        return self._inertial_frames(body)[0].copy()

    def _inertial_frames(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        """(T_link_inertial, its inverse) of ``body``, read from the engine once per body (a
        body's local inertial frame is fixed once it is loaded; ``load_object`` and
        ``remove_body`` forget the entry). Shared arrays: never modify them."""
        frames = self._frames.get(body)
        if frames is None:
            info = self.client.getDynamicsInfo(body, -1)
            T = pose_to_matrix(info[3], info[4])
            frames = self._frames[body] = (T, invert_transform(T))
        return frames

    def inertial_pose(self, body: int) -> np.ndarray:
        """(4, 4) T_world_inertial as pybullet reports it (for tests and diagnostics)."""
        pos, orn = self.client.getBasePositionAndOrientation(body)
        return pose_to_matrix(pos, orn)

    def pose(self, body: int) -> np.ndarray:
        """(4, 4) T_world_link: the pose of the base link frame (the object frame)."""
        return self.inertial_pose(body) @ self._inertial_frames(body)[1]

    def set_pose(self, body: int, T_world_link: np.ndarray) -> None:
        """Move the base link frame to ``T_world_link`` (4×4, world); velocities unchanged."""
        pos, orn = matrix_to_pose(np.asarray(T_world_link, dtype=np.float64) @ self._inertial_frames(body)[0])
        self.client.resetBasePositionAndOrientation(body, pos, orn)

    def collision_vertices(self, body: int) -> np.ndarray:
        """(n, 3) float64 world positions (m) of the base's collision-mesh vertices as pybullet
        holds them (``getMeshData``, inertial frame, moved by pybullet's own base pose): an
        engine-side witness of where the geometry is, independent of ``pose``."""
        _, verts = self.client.getMeshData(body, -1)
        v = np.asarray(verts, dtype=np.float64).reshape(-1, 3)
        T = self.inertial_pose(body)
        return v @ T[:3, :3].T + T[:3, 3]

    def velocity(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        """Linear (m/s) and angular (rad/s) base velocity in the world frame, each (3,)."""
        lin, ang = self.client.getBaseVelocity(body)
        return np.asarray(lin, dtype=np.float64), np.asarray(ang, dtype=np.float64)

    def min_distance(self, body_a: int, body_b: int, max_distance: float = 0.0) -> float | None:
        """Smallest signed distance (m, negative = penetration) between two bodies within
        ``max_distance``, or None when they are farther apart."""
        pts = self.client.getClosestPoints(body_a, body_b, float(max_distance))
        if not pts:
            return None
        return float(min(p[8] for p in pts))

    def contact_bodies(self, body: int) -> set[int]:
        """Bodies currently in contact with ``body`` (after the last step)."""
        return {int(p[2]) for p in self.client.getContactPoints(bodyA=body)}

    @property
    def saved_state_count(self) -> int:
        """Snapshots this world holds (``save_state`` not yet freed by ``remove_state``/``close``)."""
        return len(self._states)

    def save_state(self) -> int:
        sid = self.client.saveState()
        self._states.add(sid)
        return sid

    def restore_state(self, state_id: int) -> None:
        self.client.restoreState(stateId=state_id)

    def remove_state(self, state_id: int) -> None:
        self.client.removeState(state_id)
        self._states.discard(state_id)

    @contextlib.contextmanager
    def saved_state(self) -> Iterator[int]:
        """Snapshot the world; restore it and free the snapshot on exit (no leaked states)."""
        sid = self.save_state()
        try:
            yield sid
        finally:
            self.restore_state(sid)
            self.remove_state(sid)

    # -- camera ----------------------------------------------------------------------
    def camera_image(self, view_gl: np.ndarray, projection_gl: np.ndarray, width: int, height: int
                     ) -> tuple[np.ndarray, np.ndarray]:
        """Render with the renderer in use (``renderer_in_use``), no shadows.

        view_gl: (4, 4) OpenGL view matrix (T_glcam_world, camera x right, y up, z backward);
        projection_gl: (4, 4) OpenGL projection matrix. Returns the depth buffer (height, width)
        float64 (non-linear window depth in [0, 1], 1 = nothing) and the body id per pixel
        (height, width) int64 (negative = no body).
        """
        renderer = pybullet.ER_BULLET_HARDWARE_OPENGL if self.renderer_in_use == "egl" else pybullet.ER_TINY_RENDERER
        # pybullet takes column-major 4×4 matrices as flat lists.
        _, _, _, zbuf, seg = self.client.getCameraImage(
            width, height, viewMatrix=np.asarray(view_gl).T.ravel().tolist(),
            projectionMatrix=np.asarray(projection_gl).T.ravel().tolist(), renderer=renderer, shadow=0)
        return (np.asarray(zbuf, dtype=np.float64).reshape(height, width),
                np.asarray(seg, dtype=np.int64).reshape(height, width))

    # -- rays ------------------------------------------------------------------------
    def ray_test(self, origins: np.ndarray, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Batched ray casts from (n, 3) origins to (n, 3) targets (world, m).

        Returns the first hit body id per ray ((n,) int64, -1 = no hit) and the hit
        fraction along the segment ((n,) float64, 1.0 = no hit).
        """
        origins = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        targets = np.asarray(targets, dtype=np.float64).reshape(-1, 3)
        n = len(origins)
        body = np.full(n, -1, dtype=np.int64)
        frac = np.ones(n, dtype=np.float64)
        batch = pybullet.MAX_RAY_INTERSECTION_BATCH_SIZE - 1
        for start in range(0, n, batch):
            hits = self.client.rayTestBatch(origins[start:start + batch].tolist(),
                                            targets[start:start + batch].tolist(), numThreads=0)
            body[start:start + len(hits)] = [h[0] for h in hits]
            frac[start:start + len(hits)] = [h[2] for h in hits]
        return body, frac
