"""Area-weighted sampling on triangles, shared by the object and furniture families.

trimesh's ``sample_surface(mesh, n, seed=…)`` does the same job but draws differently
(one uniform per point for the face, the parallelogram-reflection method for the point,
its own generator from a seed), so switching would change every grasp table; this is
the one helper of the project instead, driven by the unit's ``np.random.Generator``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["sample_triangles"]


def sample_triangles(triangles: np.ndarray, areas: np.ndarray, n: int,
                     rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """n points uniform by area on the union of ``triangles`` (T, 3, d), d = 2 or 3.

    Draws, in this order: the n triangle indices (``rng.choice`` with p ∝ ``areas`` (T,)),
    then n uniforms r1, then n uniforms r2; the point is (1 - √r1) a + √r1 (1 - r2) b +
    √r1 r2 c. Returns (points (n, d) float64, triangle index (n,) int64).
    """
    area = np.asarray(areas, dtype=np.float64)
    face = rng.choice(len(area), size=n, p=area / area.sum())
    tri = np.asarray(triangles, dtype=np.float64)[face]
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    w = np.stack([1.0 - s, s * (1.0 - r2), s * r2], axis=1)
    return np.einsum("nk,nkj->nj", w, tri), face
