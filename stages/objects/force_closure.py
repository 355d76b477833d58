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
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from homegrasp.schemas.config.grasps import RobustnessNoise

__all__ = ["antipodal_closure", "jaw_contacts", "perturb_grasps", "robust_force_closure"]


def antipodal_closure(p1: np.ndarray, n1: np.ndarray, p2: np.ndarray, n2: np.ndarray, mu: np.ndarray | float) -> np.ndarray:
    """Two-contact force closure test.

    p1, p2: (..., 3) contact points (m); n1, n2: (..., 3) unit *outward* normals there;
    mu: (...) or scalar friction coefficient. Returns (...) bool.
    """
    d = p2 - p1
    norm = np.linalg.norm(d, axis=-1, keepdims=True)
    d = d / np.maximum(norm, 1e-12)
    cos_cone = np.cos(np.arctan(np.asarray(mu, dtype=np.float64)))
    ok1 = np.einsum("...i,...i->...", d, -n1) >= cos_cone
    ok2 = np.einsum("...i,...i->...", -d, -n2) >= cos_cone
    return ok1 & ok2 & (norm[..., 0] > 1e-9)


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


def robust_force_closure(mesh: trimesh.Trimesh, centers: np.ndarray, axes: np.ndarray, max_opening_m: float,
                         noise: RobustnessNoise, rng: np.random.Generator, intersector=None) -> np.ndarray:
    """ε_FC per grasp: fraction of ``noise.samples`` perturbed copies in force closure.

    mesh: watertight (object frame, m); centers (n, 3), axes (n, 3) unit closing axes.
    Returns (n,) float64 in [0, 1]. One batched ray cast for all n × S copies.
    """
    centers = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
    axes = np.asarray(axes, dtype=np.float64).reshape(-1, 3)
    n, S = len(centers), noise.samples
    if n == 0:
        return np.zeros(0)
    c_p, a_p, mu = perturb_grasps(centers, axes, noise, rng)
    p1, n1, p2, n2, valid = jaw_contacts(mesh, c_p.reshape(-1, 3), a_p.reshape(-1, 3), max_opening_m, intersector)
    closed = valid & antipodal_closure(np.nan_to_num(p1), n1, np.nan_to_num(p2), n2, mu.reshape(-1))
    return closed.reshape(n, S).mean(axis=1)
