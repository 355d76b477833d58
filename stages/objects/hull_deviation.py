"""How far the collision hulls stand out of the visual surface (issue 20, SPEC §2 step 3).

The physics object is the union of the convex hulls; the camera sees the visual mesh.
Their disagreement is measured as the **outward deviation** of the hull union: points
are sampled uniformly by area on the hull faces (``stages.sampling.sample_triangles``
with the object's own generator); a point inside another hull, or on a face two hulls
share (a cut: the probe just outside its own hull lies inside the other), is not on the
union's surface and is dropped, and a point on a face that coincides with an earlier
hull's face is counted once; each remaining point's deviation is its distance to the visual
mesh where it lies outside it (0 inside). Reported: p99 and max of that deviation, the
share of the union's surface farther out than ``above_m`` (2 mm) and the hull count.

Signed distance: ``trimesh.proximity.signed_distance`` (exact closest point on the
triangles; positive inside a watertight mesh). For a visual mesh that is not watertight
the inside is undefined and the unsigned distance is used (an upper bound).
Frames: visual mesh and hulls in one frame (the object frame), metres.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import trimesh

from homegrasp.schemas.objects import HullDeviation
from homegrasp.schemas.tolerances import HULL_INSIDE_TOL_M, HULL_PROBE_OFFSET_M

from ..sampling import sample_triangles

__all__ = ["DEVIATION_POINTS", "ABOVE_M", "outward_deviation", "hull_deviation"]

DEVIATION_POINTS = 4000  # points sampled on the hull faces per object
ABOVE_M = 0.002  # the share of the union's surface farther out than this is reported


def _hull_planes(hull: trimesh.Trimesh) -> np.ndarray:
    """(P, 4) outward unit plane equations n·x + d of a convex ``hull`` (≤ 0 inside)."""
    n = np.asarray(hull.face_normals, dtype=np.float64)
    d = -np.einsum("ij,ij->i", n, np.asarray(hull.triangles_center, dtype=np.float64))
    return np.column_stack([n, d])


def outward_deviation(vertices: np.ndarray, faces: np.ndarray, hulls: Sequence[np.ndarray],
                      rng: np.random.Generator, n_points: int = DEVIATION_POINTS) -> tuple[np.ndarray, bool]:
    """Outward deviation (m, ≥ 0) of points on the surface of the union of ``hulls``
    (each a (k, 3) vertex array) from the visual mesh (``vertices`` (V, 3), ``faces`` (F, 3)).

    Draws ``n_points`` points by area over all hull faces (one ``sample_triangles`` call),
    drops those inside another hull. Returns (deviation of the rest (n,), signed: False
    where the visual mesh is open and the unsigned distance was used)."""
    meshes = [trimesh.convex.convex_hull(np.asarray(h, dtype=np.float64)) for h in hulls]
    tris = np.concatenate([m.triangles for m in meshes])
    owner = np.concatenate([np.full(len(m.faces), i) for i, m in enumerate(meshes)])
    areas = np.concatenate([m.area_faces for m in meshes])
    pts, face = sample_triangles(tris, areas, n_points, rng)
    own = owner[face]
    normal = np.concatenate([m.face_normals for m in meshes])[face]
    probe = pts + HULL_PROBE_OFFSET_M * normal  # just outside the point's own hull
    keep = np.ones(len(pts), dtype=bool)
    for j, m in enumerate(meshes):
        planes = _hull_planes(m)
        other = own != j
        depth = (pts @ planes[:, :3].T + planes[:, 3]).max(axis=1)  # > 0 outside hull j
        probe_depth = (probe @ planes[:, :3].T + planes[:, 3]).max(axis=1)
        keep &= ~(other & (depth < -HULL_INSIDE_TOL_M))  # inside another hull
        keep &= ~(other & (probe_depth < -HULL_INSIDE_TOL_M))  # on a face shared with the hull beyond it (a cut)
        keep &= ~((own > j) & (depth <= HULL_INSIDE_TOL_M))  # on a face coinciding with an earlier hull's: count once
    pts = pts[keep]
    visual = trimesh.Trimesh(np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64), process=False)
    if visual.is_watertight:
        return np.maximum(-trimesh.proximity.signed_distance(visual, pts), 0.0), True
    _closest, dist, _tri = trimesh.proximity.closest_point(visual, pts)
    return np.asarray(dist, dtype=np.float64), False


def hull_deviation(vertices: np.ndarray, faces: np.ndarray, hulls: Sequence[np.ndarray],
                   rng: np.random.Generator, n_points: int = DEVIATION_POINTS,
                   above_m: float = ABOVE_M) -> HullDeviation:
    """The ``HullDeviation`` of ``hulls`` against the visual mesh (see ``outward_deviation``)."""
    dev, signed = outward_deviation(vertices, faces, hulls, rng, n_points)
    return HullDeviation(p99_m=float(np.quantile(dev, 0.99)), max_m=float(dev.max()),
                         share_above=float(np.mean(dev > above_m)), above_m=above_m,
                         n_hulls=len(hulls), n_points=int(len(dev)), signed=signed)
