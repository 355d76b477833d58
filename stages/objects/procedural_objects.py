"""Built-in object generators: ``blocks`` (cuboids, cylinders) and ``procedural-household``.

Every shape is a union of convex parts, so the collision decomposition is exact and
free: the parts *are* the hulls (no CoACD). The visual mesh is the boolean union of
the parts (manifold3d through trimesh), watertight by construction.

Determinism: a procedural shape's parameters come from a generator seeded with a
stable hash (sha256) of its object id, never from the run seed, so an object looks
the same in every run and every dataset. Frame: z up, the object rests on z = 0
before preparation recentres it on its centre of mass. Units: metres.
"""

from __future__ import annotations

import hashlib

import numpy as np
import trimesh

from homegrasp.object_sets.builtin import BLOCKS, HOUSEHOLD_KINDS, generator_names

__all__ = ["generator_names", "make_builtin", "BLOCKS", "HOUSEHOLD_KINDS", "id_rng"]

_SECTIONS = 32  # facets of round parts: fine enough for grasping, cheap for fcl/pybullet


def id_rng(object_id: str) -> np.random.Generator:
    """Generator seeded by sha256(object_id): the shape of an object is independent of the run seed."""
    words = np.frombuffer(hashlib.sha256(object_id.encode("utf-8")).digest(), dtype="<u4")
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(words.tolist())))


# ---------------------------------------------------------------- convex part helpers
def _ring(radius: float, z: float, n: int = _SECTIONS, a0: float = 0.0, a1: float = 2 * np.pi,
          closed: bool = True) -> np.ndarray:
    a = np.linspace(a0, a1, n, endpoint=not closed)
    return np.stack([radius * np.cos(a), radius * np.sin(a), np.full(n, z)], axis=1)


def _hull(points: np.ndarray) -> np.ndarray:
    """Vertices of the convex hull of ``points`` (k, 3)."""
    return trimesh.convex.convex_hull(np.asarray(points, dtype=np.float64)).vertices.copy()


def _frustum(r0: float, r1: float, z0: float, z1: float) -> np.ndarray:
    return _hull(np.concatenate([_ring(r0, z0), _ring(r1, z1)]))


def _box(size, center=(0.0, 0.0, 0.0)) -> np.ndarray:
    return trimesh.creation.box(extents=size).vertices + np.asarray(center)


def _sector(r_in0: float, r_out0: float, z0: float, r_in1: float, r_out1: float, z1: float,
            a0: float, a1: float) -> np.ndarray:
    """Convex piece of a (possibly flaring) annular wall between angles a0..a1."""
    pts = []
    for a in (a0, a1):
        c, s = np.cos(a), np.sin(a)
        for r, z in ((r_in0, z0), (r_out0, z0), (r_in1, z1), (r_out1, z1)):
            pts.append((r * c, r * s, z))
    return _hull(np.array(pts))


def _wall(r_in0, r_out0, z0, r_in1, r_out1, z1, n: int = 16) -> list[np.ndarray]:
    step = 2 * np.pi / n
    overlap = 0.15 * step  # neighbours overlap so their union is one solid
    return [_sector(r_in0, r_out0, z0, r_in1, r_out1, z1, k * step - overlap, (k + 1) * step + overlap)
            for k in range(n)]


def _handle(x_attach: float, z_low: float, z_high: float, reach: float, thickness: float,
            width: float, n: int = 6) -> list[np.ndarray]:
    """A C-shaped handle in the x-z plane from (x_attach, z_low) to (x_attach, z_high)."""
    zc, rz = 0.5 * (z_low + z_high), 0.5 * (z_high - z_low)
    angles = np.linspace(-np.pi / 2, np.pi / 2, n + 1)
    parts = []
    for a0, a1 in zip(angles[:-1], angles[1:]):
        pts = []
        for a in (a0, a1):
            for dr in (0.0, thickness):
                x = x_attach - 0.3 * thickness + (reach + dr) * np.cos(a)
                z = zc + (rz + dr) * np.sin(a)
                for y in (-0.5 * width, 0.5 * width):
                    pts.append((x, y, z))
        parts.append(_hull(np.array(pts)))
    return parts


# ---------------------------------------------------------------- household shapes
def _household_parts(kind: str, rng: np.random.Generator) -> list[np.ndarray]:
    u = rng.uniform
    if kind == "box":
        a, b = sorted([u(0.035, 0.075), u(0.06, 0.20)])
        parts = [_box((b, a, u(0.03, 0.22)))]
        z = parts[0][:, 2].max()
        if u() < 0.5:  # a package with a lid flap strip
            parts.append(_box((0.6 * b, 0.2 * a, 0.006), (0.0, 0.0, z + 0.002)))
        return parts
    if kind == "can":
        r, h = u(0.025, 0.042), u(0.06, 0.16)
        return [_frustum(0.93 * r, r, 0.0, 0.008), _frustum(r, r, 0.006, h - 0.006), _frustum(r, 0.93 * r, h - 0.008, h)]
    if kind == "bottle":
        r, h = u(0.025, 0.04), u(0.14, 0.26)
        rn, body = u(0.010, 0.016), u(0.5, 0.65) * h
        neck0 = body + u(0.15, 0.25) * h
        return [_frustum(0.95 * r, r, 0.0, 0.01), _frustum(r, r, 0.009, body), _frustum(r, rn, body - 0.001, neck0),
                _frustum(rn, rn, neck0 - 0.001, h - 0.012), _frustum(1.15 * rn, 1.15 * rn, h - 0.013, h)]
    if kind in ("cup", "mug"):
        r0, h, t = u(0.028, 0.04), u(0.07, 0.11), u(0.004, 0.006)
        r1 = r0 * (u(1.0, 1.25) if kind == "cup" else u(1.0, 1.05))
        parts = [_frustum(r0, r0 + 0.1 * (r1 - r0), 0.0, t)] + _wall(r0 - t, r0, 0.0, r1 - t, r1, h)
        if kind == "mug":
            parts += _handle(r0, 0.25 * h, 0.8 * h, u(0.018, 0.028), u(0.006, 0.009), u(0.012, 0.02))
        return parts
    if kind == "bowl":
        r0, r1, h, t = u(0.03, 0.05), u(0.07, 0.10), u(0.04, 0.07), u(0.004, 0.007)
        return [_frustum(r0, r0, 0.0, t)] + _wall(r0 - t, r0, 0.0, r1 - t, r1, h, n=20)
    if kind == "plate":
        r, h = u(0.08, 0.12), u(0.012, 0.022)
        return [_frustum(0.6 * r, 0.6 * r + 0.2 * h, 0.0, 0.4 * h)] + _wall(0.55 * r, 0.6 * r + 0.2 * h, 0.3 * h,
                                                                          0.95 * r, r, h, n=24)
    if kind == "tube":
        r, L = u(0.014, 0.022), u(0.12, 0.19)
        flat = np.array([[x, y, L] for x in (-1.3 * r, 1.3 * r) for y in (-0.12 * r, 0.12 * r)])
        body = _hull(np.concatenate([_ring(r, 0.012), flat]))
        cap = _frustum(0.75 * r, 0.75 * r, 0.0, 0.013)
        parts = [cap, body]
        # lie it down: the tube's axis along x, resting on its side
        R = trimesh.transformations.rotation_matrix(np.pi / 2, (0, 1, 0))[:3, :3]
        return [p @ R.T for p in parts]
    if kind == "tool":
        L, rh = u(0.10, 0.16), u(0.010, 0.016)
        head_kind = int(rng.integers(3))
        handle = _hull(np.concatenate([_ring(rh, 0.0, 16), _ring(rh, L, 16)]))
        if head_kind == 0:  # hammer-like head across the handle end
            head = _box((u(0.08, 0.11), 0.022, 0.026), (0.0, 0.0, L + 0.012))
        elif head_kind == 1:  # spatula blade
            head = _box((u(0.05, 0.07), 0.004, u(0.06, 0.09)), (0.0, 0.0, L + 0.035))
        else:  # screwdriver shaft
            head = _frustum(0.004, 0.003, L - 0.002, L + u(0.06, 0.10))
        R = trimesh.transformations.rotation_matrix(np.pi / 2, (0, 1, 0))[:3, :3]
        return [p @ R.T for p in (handle, head)]
    raise ValueError(f"unknown household kind {kind!r}")


def _block_parts(name: str) -> list[np.ndarray]:
    shape, dims = BLOCKS[name]
    if shape == "box":
        return [_box(dims)]
    r, h = dims
    return [_frustum(r, r, -0.5 * h, 0.5 * h)]


def make_builtin(generator: str, name: str, object_id: str) -> tuple[trimesh.Trimesh, list[np.ndarray]]:
    """Build one built-in object.

    Returns (mesh, parts): the watertight union mesh (m, generator frame) and the list of
    convex parts as (k_i, 3) float64 vertex arrays in the same frame (exact hulls).
    Raises ValueError for an unknown generator or name.
    """
    if generator == "blocks":
        if name not in BLOCKS:
            raise ValueError(f"unknown block {name!r}")
        parts = _block_parts(name)
    elif generator == "procedural-household":
        kind = name.split("-", 1)[-1]
        if kind not in HOUSEHOLD_KINDS:
            raise ValueError(f"unknown household kind in {name!r}")
        parts = _household_parts(kind, id_rng(object_id))
    else:
        raise ValueError(f"unknown builtin generator {generator!r}")
    meshes = [trimesh.convex.convex_hull(p) for p in parts]
    mesh = meshes[0] if len(meshes) == 1 else trimesh.boolean.union(meshes, engine="manifold")
    # manifold output is already clean; re-processing would merge close vertices and break it
    mesh = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    return mesh, [np.asarray(m.vertices, dtype=np.float64) for m in meshes]
