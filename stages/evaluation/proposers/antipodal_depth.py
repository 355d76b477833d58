"""The ``antipodal-depth`` proposer: a model-free baseline on the noisy depth image alone.

A lower bound every learned model must beat (a small GPD-style sampler, no learning):

1. De-project the noisy depth into a point image (camera frame, m); surface normals from the
   cross product of central differences (pointing towards the camera), invalid across depth
   jumps larger than ``max_jump_m`` (they only decide where seeds may lie); the approach of a
   seed uses the PCA normal of the cloud within ``normal_radius_m`` (robust to the noise).
2. Draw ``n_seeds`` seed pixels uniformly among the valid ones (object pixels only when
   ``guided``: the ground-truth segmentation, "grasp guiding" as the thesis gave GPD).
3. Per seed, approach z = -normal (into the surface), kept only if it does not point up in the
   image (z_y ≥ -``max_upward``): the camera is upright (SPEC §0: its x-axis parallel to the
   floor, looking level or down), so such an approach never rises in the world -- the only
   world knowledge used. Then ``n_angles`` closing axes x ⟂ z. The
   TCP sits up to ``grasp_depth_m`` below the seed surface. The points of the closing slab
   (|y| < pad width / 2, z up to the finger tips) form an interval along x around the seed
   (split at gaps > ``gap_m``); it must fit the opening with ``clearance_m`` on both sides. The
   pads sweep the columns outside it (clearance + pad thickness, full pad length): the TCP goes only
   as deep as those columns are free of points (minus the clearance: the support or a
   neighbour stops it), and at least ``min_depth_m``.
4. Quality: antipodality of the interval's two end points, 0.5 (max(0, -n₁·x) + max(0, n₂·x)),
   minus ``width_penalty`` × width / max opening (narrow grips are safer), plus 0.2 × depth / grasp_depth_m.

With ``depth_check`` a candidate whose open hand or approach would run into the observed depth is
dropped (``depth_collision.collision_free``, the check ``gpnetplus`` has too; off by default).

Everything is vectorised per seed; randomness only from ``rng``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from homegrasp.schemas.conventions import deproject
from homegrasp.schemas.outcomes import SEG_FIRST_OBJECT

from .base import GraspProposal, Observation
from .depth_collision import THICKNESS_M, collision_free


def point_image(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(H, W) depth (m, 0 invalid) -> (H, W, 3) camera-frame points (NaN where invalid)."""
    h, w = depth.shape
    v, u = np.mgrid[0:h, 0:w]
    P = deproject(np.stack([u, v], axis=-1), depth.astype(np.float64), K)
    P[depth <= 0] = np.nan
    return P


def normal_image(P: np.ndarray, max_jump_m: float) -> np.ndarray:
    """(H, W, 3) points -> (H, W, 3) unit normals pointing towards the camera (NaN where undefined)."""
    N = np.full_like(P, np.nan)
    du = P[1:-1, 2:] - P[1:-1, :-2]
    dv = P[2:, 1:-1] - P[:-2, 1:-1]
    n = np.cross(du, dv)
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = n / norm
        jump = (np.abs(du[..., 2]) > max_jump_m) | (np.abs(dv[..., 2]) > max_jump_m)
        flip = np.einsum("ijk,ijk->ij", n, P[1:-1, 1:-1]) > 0
    n[flip] *= -1
    n[jump] = np.nan
    N[1:-1, 1:-1] = n
    return N


def _basis(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(z, a)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(z, e1)


def _pca_normal(Q: np.ndarray, p: np.ndarray, radius: float) -> np.ndarray | None:
    """Unit normal (towards the camera at ``p``) of the points ``Q`` (relative to p) within ``radius``:
    the least-variance axis of their covariance; None with fewer than 6 points."""
    near = Q[np.einsum("ij,ij->i", Q, Q) <= radius * radius]
    if len(near) < 6:
        return None
    _, vecs = np.linalg.eigh(np.cov(near.T))
    n = vecs[:, 0]
    return -n if n @ p > 0 else n


def _interval(x: np.ndarray, gap: float) -> tuple[float, float] | None:
    """The interval of sorted-with-gaps-<= ``gap`` values of ``x`` containing 0 (or nearest to it)."""
    if not len(x):
        return None
    xs = np.sort(x)
    breaks = np.flatnonzero(np.diff(xs) > gap)
    starts = np.concatenate([[0], breaks + 1])
    ends = np.concatenate([breaks, [len(xs) - 1]])
    lo, hi = xs[starts], xs[ends]
    inside = np.flatnonzero((lo <= 0) & (hi >= 0))
    k = int(inside[0]) if len(inside) else int(np.argmin(np.minimum(np.abs(lo), np.abs(hi))))
    return float(lo[k]), float(hi[k])


class AntipodalDepthProposer:
    uses_simulator = False

    def __init__(self, n_seeds: int = 120, n_angles: int = 8, guided: bool = True, grasp_depth_m: float = 0.02,
                 clearance_m: float = 0.008, min_depth_m: float = 0.005, gap_m: float = 0.008, max_jump_m: float = 0.01, stride: int = 2,
                 max_proposals: int = 50, normal_radius_m: float = 0.012, width_penalty: float = 0.5,
                 max_upward: float = 0.0, depth_check: bool = False,
                 depth_check_thickness_m: float = THICKNESS_M):
        self.n_seeds, self.n_angles, self.guided = int(n_seeds), int(n_angles), bool(guided)
        self.uses_segmentation = self.guided
        self.grasp_depth_m, self.clearance_m, self.gap_m = float(grasp_depth_m), float(clearance_m), float(gap_m)
        self.max_jump_m, self.stride, self.max_proposals = float(max_jump_m), int(stride), int(max_proposals)
        self.normal_radius_m, self.min_depth_m = float(normal_radius_m), float(min_depth_m)
        self.width_penalty, self.max_upward = float(width_penalty), float(max_upward)
        self.depth_check, self.depth_check_thickness_m = bool(depth_check), float(depth_check_thickness_m)

    def propose(self, obs: Observation, rng: np.random.Generator) -> list[GraspProposal]:
        g = obs.gripper
        P = point_image(obs.depth, obs.K)
        N = normal_image(P, self.max_jump_m)
        valid = np.isfinite(P[..., 2])
        seedable = valid & np.isfinite(N[..., 0])
        if self.guided:
            if obs.segmentation is None:
                raise ValueError("antipodal-depth with guided=True needs the segmentation")
            seedable &= obs.segmentation >= SEG_FIRST_OBJECT
        cloud_mask = np.zeros_like(valid)
        cloud_mask[::self.stride, ::self.stride] = valid[::self.stride, ::self.stride]
        cloud, cloud_n = P[cloud_mask], N[cloud_mask]
        seeds = np.argwhere(seedable)
        if not len(seeds) or not len(cloud):
            return []
        seeds = seeds[rng.choice(len(seeds), size=min(self.n_seeds, len(seeds)), replace=False)]
        tree = cKDTree(cloud)
        reach = g.max_opening_m / 2 + g.finger_thickness_m + self.clearance_m
        radius = float(np.hypot(reach, g.finger_length_m))
        z_tip = self.grasp_depth_m + g.tip_beyond_tcp_m           # finger tips, along the approach from the seed
        z_root = z_tip - g.finger_length_m                        # pad roots (behind the surface)
        half_w = g.finger_width_m / 2
        angles = np.arange(self.n_angles) * (np.pi / self.n_angles)
        out: list[GraspProposal] = []
        for v, u in seeds:
            p = P[v, u]
            idx = tree.query_ball_point(p, radius)
            if not idx:
                continue
            Q = cloud[idx] - p
            n = _pca_normal(Q, p, self.normal_radius_m)
            if n is None:
                continue
            z = -n
            if z[1] < -self.max_upward:  # the approach would point up in the world (see the docstring)
                continue
            e1, e2 = _basis(z)
            Qn = cloud_n[idx]
            qz = Q @ z
            for a in angles:
                x = np.cos(a) * e1 + np.sin(a) * e2
                y = np.cross(z, x)
                qx, qy = Q @ x, Q @ y
                band = (np.abs(qy) < half_w) & (qz >= z_root)
                iv = _interval(qx[band & (qz >= -self.gap_m) & (qz <= z_tip)], self.gap_m)
                if iv is None:
                    continue
                lo, hi = iv
                width = hi - lo + 2 * self.clearance_m
                if width > g.max_opening_m:
                    continue
                f_lo, f_hi = lo - self.clearance_m, hi + self.clearance_m
                slab = band & (qz >= -self.gap_m) & (qz <= z_tip) & (qx >= lo) & (qx <= hi)
                column = band & ~slab & (((qx < lo) & (qx >= f_lo - g.finger_thickness_m))
                                         | ((qx > hi) & (qx <= f_hi + g.finger_thickness_m)))
                # The pads go as deep as the columns they sweep are free (the support, a neighbour).
                tip = min(z_tip, float(qz[column].min()) - self.clearance_m) if column.any() else z_tip
                depth = tip - g.tip_beyond_tcp_m
                if depth < self.min_depth_m:
                    continue
                members = np.flatnonzero(band & (qz >= -self.gap_m) & (qz <= tip) & (qx >= lo) & (qx <= hi))
                if not len(members):
                    continue
                n1 = Qn[members[np.argmin(qx[members])]]
                n2 = Qn[members[np.argmax(qx[members])]]
                score = 0.5 * (max(0.0, -float(np.nan_to_num(n1 @ x))) + max(0.0, float(np.nan_to_num(n2 @ x))))
                T = np.eye(4)
                T[:3, 0], T[:3, 1], T[:3, 2] = x, y, z
                T[:3, 3] = p + depth * z + 0.5 * (lo + hi) * x
                out.append(GraspProposal(T_cam_grasp=T, width_m=float(width),
                                         quality=score - self.width_penalty * width / g.max_opening_m + 0.2 * depth / self.grasp_depth_m))
        out.sort(key=lambda q: -q.quality)
        if self.depth_check:
            out = collision_free(out, obs.depth, obs.K, g, self.max_proposals, thickness_m=self.depth_check_thickness_m)
        return out[:self.max_proposals]
