"""Convex decomposition for physics (SPEC §2 step 3): CoACD with a content-hash cache.

The cache key is sha256 over the cleaned, scaled mesh (float64 vertices, int64 faces)
plus the CoACD parameters, so no mesh is decomposed twice across runs or datasets.
Entries live in ``<cache_dir>/coacd/<key>.npz`` (vertices + offsets, no pickle) and
are written atomically (temporary file, then rename), so concurrent units that race
on the same mesh at worst both compute it.

Inputs that need no decomposition are detected first:
- a mesh that is (almost) convex itself -> one hull;
- a collision mesh that already consists of convex pieces (pybullet's V-HACD'd
  random objects, OCRTOC ``collision.obj``) -> those pieces (see ``pieces_if_convex``).

``tighten_hulls`` cuts hulls back to the solid they cover: each hull H becomes
conv(M ∩ H), the convex hull of the part of the solid M inside it. Since
M ∩ H ⊆ conv(M ∩ H) ⊆ H, the union still covers M and no point stands out farther than before.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError

from homegrasp.pipeline.input_cache import host_lock
from homegrasp.pipeline.io.objects import read_hulls, write_hulls
from homegrasp.schemas.config.objects import CoacdParams

from .mesh_cleaning import to_manifold

__all__ = ["mesh_hash", "is_convex", "pieces_if_convex", "decompose", "tighten_hulls"]

CONVEX_VOLUME_RATIO = 0.98  # volume / hull volume above this: treat the mesh as one convex piece


def mesh_hash(vertices: np.ndarray, faces: np.ndarray, extra: dict | None = None) -> str:
    """sha256 hex of (V, 3) float64 vertices, (F, 3) int64 faces and a JSON-able ``extra``."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(vertices, dtype="<f8").tobytes())
    h.update(np.ascontiguousarray(faces, dtype="<i8").tobytes())
    h.update(json.dumps(extra or {}, sort_keys=True).encode())
    return h.hexdigest()


def _hull_volume(points: np.ndarray) -> float:
    try:
        return float(ConvexHull(points).volume)
    except (QhullError, ValueError):
        return 0.0


def is_convex(mesh: trimesh.Trimesh, ratio: float = CONVEX_VOLUME_RATIO) -> bool:
    """True if the watertight ``mesh`` fills at least ``ratio`` of its convex hull's volume."""
    if not mesh.is_watertight:
        return False
    hv = _hull_volume(mesh.vertices)
    return hv > 0 and abs(mesh.volume) / hv >= ratio


def pieces_if_convex(pieces: Sequence[np.ndarray] | None, ratio: float = 0.9) -> list[np.ndarray] | None:
    """Return ``pieces`` (list of (k_i, 3) vertex arrays) if every piece is a non-degenerate
    convex point set -- i.e. all its points lie on its own convex hull (within 2 % of the
    piece size) -- otherwise None. ``ratio`` is the minimum fraction of points on the hull."""
    if not pieces:
        return None
    out = []
    for p in pieces:
        p = np.asarray(p, dtype=np.float64)
        if len(p) < 4 or _hull_volume(p) <= 0:
            return None
        hull = ConvexHull(p)
        # signed distances of all points to all hull planes: on-hull points have max ~0
        d = (p @ hull.equations[:, :3].T + hull.equations[:, 3]).max(axis=1)
        size = np.ptp(p, axis=0).max()
        if np.mean(d > -0.02 * size) < ratio:
            return None
        out.append(p[np.unique(hull.simplices)])
    return out


def decompose(mesh: trimesh.Trimesh, params: CoacdParams, cache_dir: Path,
              count: Callable[[str, float], None] | None = None) -> list[np.ndarray]:
    """CoACD hulls of ``mesh`` (m, its frame) as a list of (k_i, 3) float64 vertex arrays.

    Looks up ``<cache_dir>/coacd/<mesh_hash>.npz`` first; on a miss runs CoACD (fixed
    seed 0, so reruns agree), stores the result, and calls ``count("coacd_decompositions", 1)``.
    Cache hits call ``count("coacd_cache_hits", 1)``. A miss is computed under a host lock
    (``<cache_dir>/coacd/.<mesh_hash>.lock``): a second process that needs the same entry
    meanwhile waits for it and reads it.
    """
    import coacd

    key = mesh_hash(mesh.vertices, mesh.faces, {"coacd": params.model_dump(mode="json"), "v": 1})
    path = Path(cache_dir) / "coacd" / f"{key}.npz"
    if not path.is_file():
        # processes of one host that need the same decomposition (pool workers, concurrent runs on
        # one cache) wait for the first one instead of running CoACD again
        with host_lock(path.with_name(f".{key}.lock")):
            if not path.is_file():
                coacd.set_log_level("error")
                parts = coacd.run_coacd(coacd.Mesh(np.asarray(mesh.vertices, dtype=np.float64),
                                                   np.asarray(mesh.faces, dtype=np.int32)),
                                        threshold=params.threshold, max_convex_hull=params.max_convex_hull,
                                        preprocess_resolution=params.preprocess_resolution,
                                        resolution=params.resolution, mcts_nodes=params.mcts_nodes,
                                        mcts_iterations=params.mcts_iterations, decimate=params.decimate,
                                        max_ch_vertex=params.max_ch_vertex, seed=0)
                hulls = [np.asarray(v, dtype=np.float64) for v, _f in parts if len(v) >= 4]
                if count:
                    count("coacd_decompositions", 1)
                write_hulls(path, hulls)
                return hulls
    hulls = read_hulls(path)
    if count:
        count("coacd_cache_hits", 1)
    return hulls


def tighten_hulls(solid: trimesh.Trimesh, hulls: Sequence[np.ndarray]) -> list[np.ndarray]:
    """Each hull (a (k, 3) vertex array, m) replaced by the convex hull of the part of
    ``solid`` (closed 2-manifold, same frame) inside it: conv(M ∩ H), with manifold3d's
    boolean intersection and hull. A hull that holds no volume of the solid is dropped.
    The union of the result covers as much of the solid as the union of ``hulls`` and lies
    inside it (up to float32 rounding, ~1e-8 m); returned as (k', 3) float64 arrays."""
    import manifold3d

    m = to_manifold(solid)
    out = []
    for h in hulls:
        cut = m ^ manifold3d.Manifold.hull_points(np.asarray(h, dtype=np.float64))
        if cut.is_empty():
            continue
        pts = np.asarray(cut.hull().to_mesh().vert_properties, dtype=np.float64)[:, :3]
        if len(pts) >= 4 and _hull_volume(pts) > 0:
            out.append(pts)
    return out
