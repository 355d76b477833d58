"""Units, frames and quaternion conventions (SPEC §0) as small array functions.

- Units: metres, radians, kilograms, seconds. World z up, gravity -9.81 m/s².
- Grasp (TCP) frame: x = closing axis (contact 1 -> contact 2), z = approach, y = z × x.
- Camera frame: OpenCV (x right, y down, z forward). Pixel (u, v) = (column, row),
  integer values at pixel centres; ``project`` / ``deproject`` are the pinhole model,
  ``look_at`` the camera pose with its x-axis parallel to the floor.
- Quaternions: scalar-first (w, x, y, z), unit norm, w >= 0.
- Transforms are 4×4 float64 matrices named ``T_to_from``: p_to = T_to_from @ p_from.
- Object frame: the frame a prepared object's meshes (visual.obj, collision.obj), hulls
  (hulls.npz) and grasp table are written in (origin at the centre of mass, axes those of
  the source mesh, metres before the drop scale). ``T_world_obj`` in a shard, in a
  ``SettledScene`` and everywhere else is the pose of this frame, i.e. of the URDF's
  base *link* frame. pybullet's own base poses speak about the base *inertial* frame,
  which ``URDF_USE_INERTIA_FROM_FILE`` rotates onto the principal axes of an inertia
  tensor with off-diagonal terms (pybullet duck 35.6°, torus 16.5°, bunny 9.3°; a box
  0°). Choice: objects stay in their source axes; only the physics wrapper
  (``stages.physics.PhysicsWorld``) knows the inertial frame and converts every pose it
  reads or writes, T_world_link = T_world_inertial · T_link_inertial⁻¹.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from .tolerances import COINCIDENT_M, PARALLEL_SIN

try:  # scipy >= 1.16: Rotation's compiled (Cython) backend for numpy input of (n, 4)
    from scipy.spatial.transform import _rotation_cy as _ROTATION_BACKEND
except ImportError:  # pragma: no cover - older scipy: the public API only
    _ROTATION_BACKEND = None

GRAVITY = (0.0, 0.0, -9.81)


def canonical_quat(q_wxyz: np.ndarray) -> np.ndarray:
    """Normalise (..., 4) wxyz quaternions and flip signs so that w >= 0."""
    q = np.asarray(q_wxyz, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0.0, -q, q)


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 4) canonical wxyz quaternions."""
    R = np.asarray(R, dtype=np.float64)
    xyzw = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat()
    wxyz = np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1)
    return canonical_quat(wxyz).reshape(R.shape[:-2] + (4,))


def quat_to_matrix(q_wxyz: np.ndarray) -> np.ndarray:
    """(..., 4) wxyz quaternions -> (..., 3, 3) rotation matrices."""
    q = np.asarray(q_wxyz, dtype=np.float64)
    xyzw = np.concatenate([q[..., 1:], q[..., :1]], axis=-1)
    return xyzw_quat_to_matrix(xyzw)


def xyzw_quat_to_matrix(q_xyzw: np.ndarray) -> np.ndarray:
    """(..., 4) scalar-last quaternions (pybullet's order; only the physics boundary has them)
    -> (..., 3, 3) rotation matrices, the numbers ``quat_to_matrix`` gives for the same
    rotation in wxyz. ``Rotation.from_quat(q).as_matrix()``: for (n, 4) input scipy hands both
    steps to its compiled backend, and calling that backend directly gives the same numbers
    without the array-API dispatch around it (~9 -> ~3 µs per call; the physics wrapper
    converts every pose it reads)."""
    q = np.asarray(q_xyzw, dtype=np.float64)
    flat = q.reshape(-1, 4)
    if _ROTATION_BACKEND is None:
        R = Rotation.from_quat(flat).as_matrix()
    else:
        R = np.asarray(_ROTATION_BACKEND.as_matrix(_ROTATION_BACKEND.from_quat(flat, normalize=True, copy=True,
                                                                              scalar_first=False)))
    return R.reshape(q.shape[:-1] + (3, 3))



def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b of (..., 4) wxyz quaternions (rotation b first, then a)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], -1)


def xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    """pybullet order (x, y, z, w) -> ours (w, x, y, z). Use only at the engine boundary."""
    q = np.asarray(q, dtype=np.float64)
    return np.concatenate([q[..., 3:], q[..., :3]], axis=-1)


def wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    """ours (w, x, y, z) -> pybullet order (x, y, z, w)."""
    q = np.asarray(q, dtype=np.float64)
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def make_transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation and (..., 3) translation -> (..., 4, 4) transform."""
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    T = np.zeros(R.shape[:-2] + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def invert_transform(T: np.ndarray) -> np.ndarray:
    """Inverse of (..., 4, 4) rigid transforms."""
    T = np.asarray(T, dtype=np.float64)
    R = np.swapaxes(T[..., :3, :3], -1, -2)
    return make_transform(R, -(R @ T[..., :3, 3:4])[..., 0])


def intrinsic_matrix(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """3×3 pinhole matrix K (pixels)."""
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def project(points_cam: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(..., 3) camera-frame points (m, z > 0) and (3, 3) pinhole K -> (..., 2) float64 pixel (u, v)."""
    p = np.asarray(points_cam, dtype=np.float64)
    z = p[..., 2]
    return np.stack([K[0, 0] * p[..., 0] / z + K[0, 2], K[1, 1] * p[..., 1] / z + K[1, 2]], axis=-1)


def deproject(uv: np.ndarray, depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(..., 2) pixel (u, v), (...) depths (m along the optical axis z) and K -> (..., 3) camera-frame points (m)."""
    uv = np.asarray(uv, dtype=np.float64)
    d = np.asarray(depth, dtype=np.float64)
    x = (uv[..., 0] - K[0, 2]) / K[0, 0] * d
    y = (uv[..., 1] - K[1, 2]) / K[1, 1] * d
    return np.stack([x, y, d], axis=-1)


class DegenerateView(ValueError):
    """The look-to direction is vertical: the camera x-axis cannot be parallel to the floor."""


def look_at(origin: np.ndarray, target: np.ndarray, up: np.ndarray = np.array([0.0, 0.0, 1.0])) -> np.ndarray:
    """T_world_cam (4, 4) of an OpenCV camera at ``origin`` (3,) looking at ``target`` (3,), world m.

    z = unit(target - origin); x = unit(z × up) (parallel to the floor); y = z × x (down).
    Raises DegenerateView when the view direction is within ~0.06° of vertical.
    """
    origin = np.asarray(origin, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - origin
    norm = np.linalg.norm(z)
    if norm < COINCIDENT_M:
        raise DegenerateView("camera origin and look-to point coincide")
    z /= norm
    x = np.cross(z, up)
    nx = np.linalg.norm(x)
    if nx < PARALLEL_SIN:
        raise DegenerateView("view direction is vertical")
    x /= nx
    y = np.cross(z, x)
    return make_transform(np.stack([x, y, z], axis=1), origin)


def rotation_about_x(omega: np.ndarray) -> np.ndarray:
    """(n,) angles (rad) -> (n, 3, 3) rotations about the grasp x-axis (contacts stay fixed)."""
    omega = np.asarray(omega, dtype=np.float64)
    c, s = np.cos(omega), np.sin(omega)
    R = np.zeros(omega.shape + (3, 3))
    R[..., 0, 0] = 1.0
    R[..., 1, 1] = c
    R[..., 1, 2] = -s
    R[..., 2, 1] = s
    R[..., 2, 2] = c
    return R


def orientation_angles(n: int = 12) -> np.ndarray:
    """The n distinct orientations omega_k = k * 2pi / n (not linspace(0, 2pi, n): SPEC slips)."""
    return np.arange(n) * (2.0 * np.pi / n)


def camera_inclination(T_world_cam: np.ndarray) -> np.ndarray:
    """Camera inclination phi relative to the workspace normal (world +z).

    T_world_cam: (n, 4, 4) float64 camera poses (OpenCV camera frame, world z up).
    Returns (n,) float64 radians in [0, pi]: the angle between the direction from the
    scene to the camera (-z_cam) and world +z; 0 = looking straight down, pi/2 = level.
    """
    T = np.asarray(T_world_cam, dtype=np.float64)
    return np.arccos(np.clip(-T[:, 2, 2], -1.0, 1.0))


HALF_TURN_Z = np.array([0.0, 0.0, 0.0, 1.0])  # wxyz: 180° about the grasp z-axis (the jaws swap, same grasp)


def visible_first(quat: np.ndarray, tcp_cam: np.ndarray, width: np.ndarray) -> np.ndarray:
    """(n, 4) wxyz R_cam_grasp -> (n, 4) float32 wxyz of the same grasps with the closing axis x
    pointing from the visible contact (of the two contacts TCP ∓ (w/2)·x the one nearer the camera,
    the rule of ``stages.scenes.contact_projection.nearer_contact``) to the hidden one: R · Rz(180°)
    where the stored x points the other way. The parallel-jaw grasp is symmetric about its approach axis, so this is
    the same grasp; without it the x-axis sign at a pixel follows the order in which the grasp
    sampler found the two contacts, which nothing in the image shows (eq. 5.3 scores R and
    R · Rz(180°) as 90° apart, so a network would be asked to learn a coin flip). The GP-net+
    training view (``training.views.gpnetplus_targets``) and the GP-net+ export
    (``pipeline.io.export_gpnetplus``) both turn the stored rotations with it.
    tcp_cam (n, 3) m camera frame; width (n,) m."""
    quat = np.asarray(quat, dtype=np.float64).reshape(-1, 4)
    if not len(quat):
        return quat.astype(np.float32)
    x = quat_to_matrix(quat)[:, :, 0]
    half = 0.5 * np.asarray(width, dtype=np.float64).reshape(-1, 1) * x
    tcp = np.asarray(tcp_cam, dtype=np.float64).reshape(-1, 3)
    backwards = np.linalg.norm(tcp + half, axis=1) < np.linalg.norm(tcp - half, axis=1)
    out = quat.copy()
    out[backwards] = canonical_quat(quat_multiply(quat[backwards], HALF_TURN_Z))
    return out.astype(np.float32)
