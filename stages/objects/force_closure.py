"""Robust force closure ε_FC of parallel-jaw grasps (SPEC §2), vectorised with numpy.

Contact model: two point contacts with Coulomb friction μ. Two such contacts are in
force closure iff the line joining them lies inside both friction cones (Nguyen's
antipodal condition): with outward surface normals n1, n2 and d = (p2 − p1)/|p2 − p1|,
    d · (−n1) ≥ cos(atan μ)   and   (−d) · (−n2) ≥ cos(atan μ).

A grasp is (centre c, closing axis x) in the object frame. Its contacts are where the
open jaws, starting at c ∓ (W/2)·x (W = maximum opening), first touch the surface when
closing along ±x (ray casting; a jaw that starts inside the object hits a back face
and the copy is not in closure).

ε_FC = the fraction of S perturbed copies that are in force closure. The noise model is
``schemas.config.grasps.RobustnessNoise`` (exact definition there): grasp pose, object
pose and friction are perturbed per copy, all from the passed generator.

The robust Ferrari–Canny quality ε_Q (VG-dset, thesis §3.3.1, δ_Q = 0.002) uses the same
perturbed copies: per copy, the L1 Ferrari–Canny radius of the convex hull of the two
contacts' primitive wrenches (linearised friction cones with unit normal force, soft-finger
torsion), averaged over the copies.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError
from scipy.spatial.transform import Rotation

from homegrasp.schemas.config.grasps import RobustnessNoise
from homegrasp.schemas.config.tabletop import FerrariCannyConfig
from homegrasp.schemas.tolerances import COINCIDENT_M, NORM_FLOOR, WRENCH_RANK_TOL

__all__ = ["antipodal_closure", "jaw_contacts", "perturb_grasps", "robust_force_closure", "contact_wrenches",
           "ferrari_canny", "robust_ferrari_canny"]


def antipodal_closure(p1: np.ndarray, n1: np.ndarray, p2: np.ndarray, n2: np.ndarray, mu: np.ndarray | float) -> np.ndarray:
    """Two-contact force closure test.

    p1, p2: (..., 3) contact points (m); n1, n2: (..., 3) unit *outward* normals there;
    mu: (...) or scalar friction coefficient. Returns (...) bool.
    """
    d = p2 - p1
    norm = np.linalg.norm(d, axis=-1, keepdims=True)
    d = d / np.maximum(norm, NORM_FLOOR)
    cos_cone = np.cos(np.arctan(np.asarray(mu, dtype=np.float64)))
    ok1 = np.einsum("...i,...i->...", d, -n1) >= cos_cone
    ok2 = np.einsum("...i,...i->...", -d, -n2) >= cos_cone
    return ok1 & ok2 & (norm[..., 0] > COINCIDENT_M)


def _first_hits(intersector, origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First hit per ray: (points (m, 3), face index (m,) int, -1 if none, hit mask (m,))."""
    m = len(origins)
    pts = np.full((m, 3), np.nan)
    face = np.full(m, -1, dtype=np.int64)
    if m == 0:
        return pts, face, np.zeros(0, dtype=bool)
    tri, ray, loc = intersector.intersects_id(origins, dirs, multiple_hits=False, return_locations=True)
    pts[ray] = loc
    face[ray] = tri
    return pts, face, face >= 0


def jaw_contacts(mesh: trimesh.Trimesh, centers: np.ndarray, axes: np.ndarray, max_opening_m: float,
                 intersector=None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Where closing jaws touch the object.

    mesh: watertight triangle mesh (object frame, m); centers (m, 3), axes (m, 3) unit
    closing axes (jaw 1 moves along +axis, jaw 2 along −axis), both object frame.
    Returns (p1 (m, 3), n1 (m, 3), p2 (m, 3), n2 (m, 3), valid (m,) bool): contact points
    and outward face normals; valid where both jaws hit a front face within the opening.
    """
    intersector = intersector or mesh.ray
    half = 0.5 * max_opening_m
    c = np.asarray(centers, dtype=np.float64)
    a = np.asarray(axes, dtype=np.float64)
    origins = np.concatenate([c - half * a, c + half * a])
    dirs = np.concatenate([a, -a])
    pts, face, hit = _first_hits(intersector, origins, dirs)
    normals = np.zeros_like(pts)
    normals[hit] = mesh.face_normals[face[hit]]
    front = hit & (np.einsum("ij,ij->i", normals, dirs) < 0)  # a back face: the jaw started inside
    travel = np.where(hit, np.einsum("ij,ij->i", np.nan_to_num(pts) - origins, dirs), np.inf)
    front &= travel <= max_opening_m
    m = len(c)
    p1, p2, n1, n2 = pts[:m], pts[m:], normals[:m], normals[m:]
    valid = front[:m] & front[m:]
    # jaws meet only if contact 1 lies before contact 2 along the axis
    valid &= np.einsum("ij,ij->i", np.nan_to_num(p2 - p1), a) > 0
    return p1, n1, p2, n2, valid


def _small_rotations(rng: np.random.Generator, shape: tuple[int, ...], sigma: float) -> np.ndarray:
    rotvec = rng.normal(0.0, sigma, size=shape + (3,))
    return Rotation.from_rotvec(rotvec.reshape(-1, 3)).as_matrix().reshape(shape + (3, 3))


def perturb_grasps(centers: np.ndarray, axes: np.ndarray, noise: RobustnessNoise, rng: np.random.Generator
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """S perturbed copies of each grasp, following ``RobustnessNoise`` exactly.

    centers, axes: (n, 3) object frame. Returns (centers (n, S, 3), axes (n, S, 3), mu (n, S)).
    """
    n, S = len(centers), noise.samples
    R_g = _small_rotations(rng, (n, S), noise.grasp_rotation_sigma_rad)
    t_g = rng.normal(0.0, noise.grasp_translation_sigma_m, size=(n, S, 3))
    R_o = _small_rotations(rng, (n, S), noise.object_rotation_sigma_rad)
    t_o = rng.normal(0.0, noise.object_translation_sigma_m, size=(n, S, 3))
    mu = np.maximum(rng.normal(noise.friction_mean, noise.friction_sigma, size=(n, S)), 0.0)
    # grasp noise: rotate the closing axis about the grasp centre, shift the centre
    c_g = centers[:, None, :] + t_g
    a_g = np.einsum("nsij,nj->nsi", R_g, axes)
    # object noise: the object moves by (R_o, t_o) about its origin; express the grasp in
    # the moved object's frame: c' = R_o^T (c_g - t_o), a' = R_o^T a_g
    c_p = np.einsum("nsji,nsj->nsi", R_o, c_g - t_o)
    a_p = np.einsum("nsji,nsj->nsi", R_o, a_g)
    a_p /= np.linalg.norm(a_p, axis=-1, keepdims=True)
    return c_p, a_p, mu


def perturbed_contacts(mesh: trimesh.Trimesh, centers: np.ndarray, axes: np.ndarray, max_opening_m: float,
                       noise: RobustnessNoise, rng: np.random.Generator, intersector=None):
    """The jaw contacts of ``noise.samples`` perturbed copies of each grasp (one batched ray cast).

    centers (n, 3), axes (n, 3) in the object frame (m). Returns (p1, n1, p2, n2, valid, mu),
    each with n·S rows in grasp-major order (``valid`` (n·S,) bool, ``mu`` (n, S)), or None if n = 0.
    """
    centers = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
    axes = np.asarray(axes, dtype=np.float64).reshape(-1, 3)
    if len(centers) == 0:
        return None
    c_p, a_p, mu = perturb_grasps(centers, axes, noise, rng)
    return (*jaw_contacts(mesh, c_p.reshape(-1, 3), a_p.reshape(-1, 3), max_opening_m, intersector), mu)


def robust_force_closure(mesh: trimesh.Trimesh, centers: np.ndarray, axes: np.ndarray, max_opening_m: float,
                         noise: RobustnessNoise, rng: np.random.Generator, intersector=None) -> np.ndarray:
    """ε_FC per grasp: fraction of ``noise.samples`` perturbed copies in force closure.

    mesh: watertight (object frame, m); centers (n, 3), axes (n, 3) unit closing axes.
    Returns (n,) float64 in [0, 1]. One batched ray cast for all n × S copies.
    """
    contacts = perturbed_contacts(mesh, centers, axes, max_opening_m, noise, rng, intersector)
    if contacts is None:
        return np.zeros(0)
    p1, n1, p2, n2, valid, mu = contacts
    n, S = mu.shape
    closed = valid & antipodal_closure(np.nan_to_num(p1), n1, np.nan_to_num(p2), n2, mu.reshape(-1))
    return closed.reshape(n, S).mean(axis=1)


# ---------------------------------------------------------------- robust Ferrari-Canny (VG-dset, thesis §3.3.1)
def contact_wrenches(points: np.ndarray, inward: np.ndarray, mu: np.ndarray | float, cone_edges: int,
                     torsion_radius_m: float, torque_scale_m: float) -> np.ndarray:
    """Unit-force primitive wrenches of soft point contacts with Coulomb friction.

    points (m, c, 3) contact points (object frame, m, about the object origin = COM);
    inward (m, c, 3) unit inward normals (the direction a jaw pushes); mu (m,) or scalar;
    ``cone_edges`` edges of the linearised friction cone (unit normal force each);
    ``torsion_radius_m``: soft-finger torsional moment ±mu·r about the normal (0 = hard
    point contact); torques are divided by ``torque_scale_m``.
    Returns (m, c·(cone_edges + 2·[r > 0]), 6) wrenches [f (N), τ / torque_scale (N)].
    """
    p = np.asarray(points, dtype=np.float64)
    n = np.asarray(inward, dtype=np.float64)
    mu_a = np.broadcast_to(np.asarray(mu, dtype=np.float64), p.shape[:1])[:, None, None]
    helper = np.where(np.abs(n[..., :1]) < 0.9, np.array([1.0, 0, 0]), np.array([0, 1.0, 0]))
    t1 = np.cross(n, helper)
    t1 /= np.linalg.norm(t1, axis=-1, keepdims=True)
    t2 = np.cross(n, t1)
    ang = np.arange(cone_edges) * (2.0 * np.pi / cone_edges)
    f = (n[:, :, None, :] + mu_a[..., None] * (np.cos(ang)[None, None, :, None] * t1[:, :, None, :]
                                               + np.sin(ang)[None, None, :, None] * t2[:, :, None, :]))
    tau = np.cross(p[:, :, None, :], f) / torque_scale_m
    w = np.concatenate([f, tau], axis=-1)                                   # (m, c, e, 6)
    parts = [w.reshape(len(p), -1, 6)]
    if torsion_radius_m > 0.0:
        tor = (mu_a * torsion_radius_m / torque_scale_m) * n                # (m, c, 3)
        z = np.zeros_like(n)
        parts += [np.concatenate([z, tor], axis=-1), np.concatenate([z, -tor], axis=-1)]
    return np.concatenate(parts, axis=1)


def ferrari_canny(wrenches: np.ndarray) -> float:
    """Ferrari–Canny L1 quality of one grasp: radius of the largest origin-centred ball inside
    the convex hull of its primitive wrenches (k, 6); 0 if the origin is not strictly inside
    (no force closure) or the hull is degenerate (fewer than 6 independent directions)."""
    w = np.asarray(wrenches, dtype=np.float64)
    if len(w) < 7 or np.linalg.matrix_rank(w, tol=WRENCH_RANK_TOL) < 6:
        return 0.0
    try:
        hull = ConvexHull(w)
    except QhullError:
        return 0.0
    # equations: unit normal a and offset b with a·x + b <= 0 inside; distance of the origin = -b
    return float(max(0.0, -hull.equations[:, -1].max()))


def robust_ferrari_canny(mesh: trimesh.Trimesh, centers: np.ndarray, axes: np.ndarray, max_opening_m: float,
                         noise: RobustnessNoise, quality: FerrariCannyConfig, rng: np.random.Generator,
                         intersector=None) -> np.ndarray:
    """Robust Ferrari–Canny ε_Q per grasp (thesis §3.3.1, Dex-Net 2.0): the mean of the
    Ferrari–Canny L1 quality over ``noise.samples`` perturbed copies (the same perturbation
    model as ε_FC, ``perturb_grasps``); a copy whose jaws miss a front face scores 0.

    mesh: watertight (object frame, m, COM at the origin); centers (n, 3), axes (n, 3) unit
    closing axes. Returns (n,) float64 >= 0, in units of the unit-normal-force wrench space
    (``schemas.config.tabletop.FerrariCannyConfig``). The static VG-dset label compares it to δ_Q.
    """
    contacts = perturbed_contacts(mesh, centers, axes, max_opening_m, noise, rng, intersector)
    if contacts is None:
        return np.zeros(0)
    p1, n1, p2, n2, valid, mu = contacts
    n, S = mu.shape
    q = np.zeros(n * S)
    idx = np.flatnonzero(valid)
    if len(idx):
        pts = np.stack([p1[idx], p2[idx]], axis=1)
        inward = -np.stack([n1[idx], n2[idx]], axis=1)
        W = contact_wrenches(pts, inward, mu.reshape(-1)[idx], quality.cone_edges, quality.torsion_radius_m,
                             quality.torque_scale_m)
        q[idx] = [ferrari_canny(w) for w in W]
    return q.reshape(n, S).mean(axis=1)
