"""Image–label consistency geometry (issue 9; used by ``homegrasp check --deep``).

Pure functions on arrays, independent of the code that rendered the images and wrote
the labels: a numpy z-buffer rasteriser of a triangle mesh (not pybullet's renderer),
per-instance agreement of a rasterised mesh with a stored segmentation and clean depth,
grasp contacts rebuilt from stored records, point-to-surface distances.

Conventions (``schemas.conventions``): OpenCV camera frame, pixel (u, v) = (column,
row) with integer values at pixel centres, depth = camera z (m). A grasp record's TCP
is the midpoint of its contacts and its x-axis the closing axis contact 1 -> contact 2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from homegrasp.schemas.conventions import deproject, project, quat_to_matrix
from homegrasp.schemas.tolerances import BARYCENTRIC_SLACK, DEGENERATE_AREA_PX2, RASTER_NEAR_M, ROUNDING_SLACK

# Candidate pixels per processing chunk of the rasteriser (memory bound, ~100 MB).
_CHUNK_CANDIDATES = 2_000_000
# Triangles whose bounding box is wider than 2**this pixels are rasterised one by one.
_MAX_BATCHED_LOG2 = 5


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(4, 4) transform applied to (..., 3) points -> (..., 3) float64."""
    p = np.asarray(points, dtype=np.float64)
    return p @ T[:3, :3].T + T[:3, 3]


def rasterize_depth(vertices_cam: np.ndarray, faces: np.ndarray, K: np.ndarray, width: int, height: int,
                    near: float = RASTER_NEAR_M, far: float = np.inf) -> np.ndarray:
    """Z-buffer rasterisation of a triangle mesh given in the camera frame.

    vertices_cam: (V, 3) float64 m, OpenCV camera frame; faces: (F, 3) int vertex indices;
    K: (3, 3) pinhole matrix (px). A pixel (u, v) is covered by a triangle when its
    centre lies inside (or on an edge of) the triangle's projection; its depth is the
    perspective-correct camera z of the triangle at that pixel. Surfaces nearer than
    ``near`` or farther than ``far`` are dropped per pixel (as a renderer's clip planes),
    triangles with a vertex behind ``near`` are dropped whole.
    Returns (height, width) float64 depth (m), +inf where nothing is hit.
    """
    depth = np.full(height * width, np.inf)
    v = np.asarray(vertices_cam, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(f) == 0:
        return depth.reshape(height, width)
    z = v[:, 2]
    tri_z = z[f]
    f = f[(tri_z > near).all(axis=1)]
    if len(f) == 0:
        return depth.reshape(height, width)
    zs = np.where(z > near, z, 1.0)
    uv = project(np.column_stack([v[:, :2], zs]), K)
    P = uv[f]                                   # (F, 3, 2)
    iz = 1.0 / z[f]                             # (F, 3) inverse depth, linear in screen space
    lo = np.ceil(P.min(axis=1) - ROUNDING_SLACK).astype(np.int64)
    hi = np.floor(P.max(axis=1) + ROUNDING_SLACK).astype(np.int64)
    lo = np.maximum(lo, 0)
    hi = np.minimum(hi, [width - 1, height - 1])
    span = hi - lo + 1                          # (F, 2) pixel columns / rows of the bounding box
    # twice the signed area; degenerate (edge-on) triangles cover no pixel centre
    e1, e2 = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]
    area = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    ok = (span > 0).all(axis=1) & (np.abs(area) > DEGENERATE_AREA_PX2)
    side = np.maximum(span[:, 0], span[:, 1])
    # Small triangles in batches of one square window size (powers of two); large ones
    # one by one over their exact bounding box.
    bucket = np.where(ok, np.ceil(np.log2(np.maximum(side, 1))).astype(np.int64), -1)
    batches = []
    for b in np.unique(bucket[bucket >= 0]):
        idx = np.flatnonzero(bucket == b)
        if b <= _MAX_BATCHED_LOG2:
            S = 1 << int(b)
            per = max(1, _CHUNK_CANDIDATES // (S * S))
            batches += [(idx[k:k + per], S, S) for k in range(0, len(idx), per)]
        else:
            batches += [(idx[k:k + 1], int(span[i, 0]), int(span[i, 1])) for k, i in enumerate(idx)]
    for t, Su, Sv in batches:
        du, dv = np.meshgrid(np.arange(Su), np.arange(Sv), indexing="xy")
        du, dv = du.ravel(), dv.ravel()
        uu = lo[t, 0][:, None] + du[None]
        vv = lo[t, 1][:, None] + dv[None]
        inside = (du[None] < span[t, 0][:, None]) & (dv[None] < span[t, 1][:, None])
        p0, p1, p2 = P[t, 0][:, None], P[t, 1][:, None], P[t, 2][:, None]  # (n, 1, 2)
        w0 = (p1[..., 0] - uu) * (p2[..., 1] - vv) - (p1[..., 1] - vv) * (p2[..., 0] - uu)
        w1 = (p2[..., 0] - uu) * (p0[..., 1] - vv) - (p2[..., 1] - vv) * (p0[..., 0] - uu)
        w2 = (p0[..., 0] - uu) * (p1[..., 1] - vv) - (p0[..., 1] - vv) * (p1[..., 0] - uu)
        a = area[t][:, None]
        w0, w1, w2 = w0 / a, w1 / a, w2 / a       # barycentrics, sum 1
        tol = -BARYCENTRIC_SLACK
        inside &= (w0 >= tol) & (w1 >= tol) & (w2 >= tol)
        inv = w0 * iz[t, 0][:, None] + w1 * iz[t, 1][:, None] + w2 * iz[t, 2][:, None]
        dz = 1.0 / np.where(inside & (inv > 0), inv, np.nan)
        inside &= np.isfinite(dz) & (dz >= near) & (dz <= far)
        pix = (vv * width + uu)[inside]
        np.minimum.at(depth, pix, dz[inside])
    return depth.reshape(height, width)


@dataclass(frozen=True)
class InstanceAgreement:
    """How one rasterised instance agrees with the stored image.

    seg_pixels:    pixels the segmentation gives the instance
    coverage:      share of those that the rasterised mesh covers (its own silhouette)
    depth_pixels:  of those, pixels where the instance is the nearest rasterised object
    depth_share:   share of ``depth_pixels`` with |rasterised depth - depth_clean| <= tol
    depth_median:  median |rasterised depth - depth_clean| over ``depth_pixels`` (m)
    """

    seg_pixels: int
    coverage: float
    depth_pixels: int
    depth_share: float
    depth_median: float


def instance_agreement(own_depth: np.ndarray, nearest: np.ndarray, is_instance: np.ndarray,
                       depth_clean: np.ndarray, depth_tolerance_m: float) -> InstanceAgreement:
    """Agreement of one instance's rasterisation with the stored image.

    own_depth:   (H, W) rasterised depth of this instance alone (m, inf = not covered)
    nearest:     (H, W) bool, this instance is the nearest of all rasterised instances
    is_instance: (H, W) bool, the stored segmentation shows this instance
    depth_clean: (H, W) stored clean depth (m)
    """
    n_seg = int(is_instance.sum())
    covered = is_instance & np.isfinite(own_depth)
    both = covered & nearest
    diff = np.abs(own_depth[both] - depth_clean[both].astype(np.float64))
    return InstanceAgreement(seg_pixels=n_seg, coverage=float(covered.sum() / n_seg) if n_seg else 1.0,
                             depth_pixels=int(both.sum()),
                             depth_share=float(np.mean(diff <= depth_tolerance_m)) if len(diff) else 1.0,
                             depth_median=float(np.median(diff)) if len(diff) else 0.0)


def record_contacts(tcp_cam: np.ndarray, quat_cam: np.ndarray, width: np.ndarray) -> np.ndarray:
    """Contacts of stored grasp records in the camera frame.

    tcp_cam: (n, 3) m; quat_cam: (n, 4) wxyz R_cam_grasp; width: (n,) m.
    Returns (n, 2, 3) float64: contact 1 = tcp − x·w/2, contact 2 = tcp + x·w/2.
    """
    tcp = np.asarray(tcp_cam, dtype=np.float64).reshape(-1, 3)
    if len(tcp) == 0:
        return np.zeros((0, 2, 3))
    x = quat_to_matrix(np.asarray(quat_cam, dtype=np.float64).reshape(-1, 4))[:, :, 0]
    half = 0.5 * np.asarray(width, dtype=np.float64).reshape(-1, 1) * x
    return np.stack([tcp - half, tcp + half], axis=1)


def nearer_of_two(contacts_cam: np.ndarray) -> np.ndarray:
    """(n, 2, 3) camera-frame contacts -> (n, 3) the one nearer the camera centre."""
    d = np.linalg.norm(contacts_cam, axis=2)
    return contacts_cam[np.arange(len(contacts_cam)), np.argmin(d, axis=1)] if len(d) else np.zeros((0, 3))


def deprojection_error(uv: np.ndarray, contact_cam: np.ndarray, depth_clean: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(n,) distance (m) between the camera-frame contact (n, 3) and pixel (u, v) (n, 2)
    de-projected with the clean depth at that pixel (inf where the depth is 0)."""
    uv = np.asarray(uv, dtype=np.int64).reshape(-1, 2)
    d = depth_clean[uv[:, 1], uv[:, 0]].astype(np.float64)
    back = deproject(uv, d, K)
    err = np.linalg.norm(back - np.asarray(contact_cam, dtype=np.float64).reshape(-1, 3), axis=1)
    return np.where(d > 0, err, np.inf)


def surface_distance(mesh: trimesh.Trimesh, points_obj: np.ndarray) -> np.ndarray:
    """(n,) unsigned distance (mesh units) from (n, 3) points to the surface of ``mesh``
    (both in the same frame)."""
    p = np.asarray(points_obj, dtype=np.float64).reshape(-1, 3)
    if len(p) == 0:
        return np.zeros(0)
    _, dist, _ = trimesh.proximity.closest_point(mesh, p)
    return np.asarray(dist, dtype=np.float64)


def convex_pieces(hulls: list[np.ndarray]) -> list[trimesh.Trimesh]:
    """Convex hull meshes of (k_i, 3) vertex arrays, built once per object so that
    ``hull_signed_distance`` does not rebuild them (and their face trees) at every call."""
    return [trimesh.convex.convex_hull(np.asarray(verts, dtype=np.float64)) for verts in hulls]


def hull_signed_distance(hulls: list[np.ndarray] | list[trimesh.Trimesh], points: np.ndarray) -> np.ndarray:
    """(n,) signed distance (m, negative inside) from (n, 3) points to the union of convex
    hulls (each (k_i, 3) vertices, or a ``convex_pieces`` mesh; same frame as the points):
    the collision geometry the physics sees. Exact outside the union; inside, minus the
    largest depth inside any one hull (a lower bound of the depth below the union's surface)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    pieces = [h if isinstance(h, trimesh.Trimesh) else convex_pieces([h])[0] for h in hulls]
    if not pieces or len(p) == 0:
        return np.full(len(p), np.inf)
    # (pieces, n) largest plane excess: <= 0 inside (minus the depth), a lower bound of the
    # distance outside -- so a piece is measured exactly only where it can still be nearest.
    excess = np.stack([(p @ h.face_normals.T - np.einsum("ij,ij->i", h.face_normals, h.triangles[:, 0])).max(axis=1)
                       for h in pieces])
    out = excess.min(axis=0)
    outside = np.flatnonzero(out > 0)
    best = np.full(len(outside), np.inf)
    for k in np.argsort(excess[:, outside].mean(axis=1)) if len(outside) else []:
        todo = excess[k, outside] < best
        if todo.any():
            _, dist, _ = trimesh.proximity.closest_point(pieces[k], p[outside[todo]])
            best[todo] = np.minimum(best[todo], dist)
    out[outside] = best
    return out
