"""Load, clean, repair and validate object meshes (SPEC §2 step 1).

Every problem is a ``UnitRejected`` with a specific reason, so one broken file never
stops a run. Reasons (prefixes are stable, tests match them):

- ``empty file``, ``unreadable mesh``, ``no geometry``, ``unsupported format``
- ``non-finite vertices``            NaN/inf coordinates
- ``non-manifold``                   edges shared by more than two faces that repair could not fix
- ``not watertight``                 open after hole filling (and no source hulls)
- ``zero volume``                    flat or degenerate
- ``too large`` / ``too small``      extent outside the configured range (wrong units)
- ``urdf``                           a URDF without a usable mesh, or a missing mesh file

Repairs come before any rejection (``repair_nonmanifold``): trimesh's repair functions
(merge, degenerate/duplicate faces, hole filling, winding), then the closed shells a
non-manifold surface is made of are separated at its bad edges, open sheets hanging
at them (fins) dropped, and the shells united with manifold3d; voxel re-meshing
(manifold3d level set over the filled voxel grid) only as a last resort, accepted
only within ``max_voxel_volume_change`` of the input's enclosed volume. Every repair
is a note starting with ``REPAIR_PREFIX`` (the object record's ``notes``), besides the
older ``filled holes`` / ``dropped … faces`` notes (``is_repair_note``).

Frames: meshes stay in their source frame (scaled); recentring is done by preparation.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from homegrasp.pipeline.io.meshes import MESH_SUFFIXES, read_mesh
from homegrasp.pipeline.stage import UnitRejected
from homegrasp.schemas.objects import REPAIR_PREFIX, is_repair_note  # noqa: F401  (the notes' vocabulary)
from homegrasp.schemas.tolerances import (
    COINCIDENT_M,
    DEGENERATE_FACE_HEIGHT_M,
    FLAT_EXTENT_RATIO,
    MIN_SHELL_VOLUME_M3,
    NORM_FLOOR,
    RAY_START_INSET_M,
    ZERO_VOLUME_M3,
)

VOXEL_CELLS = (64, 128)  # voxels along the longest extent, tried in order (last resort only)
VOXEL_MAX_CELLS = 256  # bound of the resolution picked from the smallest feature (grid of at most 256^3)
VOXELS_PER_FEATURE = 2  # voxels across the smallest feature
THICKNESS_PROBES = 1000  # faces whose inward thickness is probed (every k-th face)


def smallest_feature_m(m: trimesh.Trimesh) -> float:
    """The mesh's smallest feature (m): the 5th percentile of its local thickness, measured
    by a ray from the centres of up to ``THICKNESS_PROBES`` faces (every k-th, no draw)
    inward along the face normal to the first surface it meets; the thinnest extent of the
    oriented bounding box where no ray hits."""
    idx = np.arange(0, len(m.faces), max(1, len(m.faces) // THICKNESS_PROBES))
    n = np.asarray(m.face_normals, dtype=np.float64)[idx]
    origin = np.asarray(m.triangles_center, dtype=np.float64)[idx] - RAY_START_INSET_M * n
    loc, ray, _ = m.ray.intersects_location(origin, -n, multiple_hits=False)
    d = np.linalg.norm(loc - origin[ray], axis=1) if len(ray) else np.zeros(0)
    d = d[d > RAY_START_INSET_M]
    return float(np.percentile(d, 5)) if len(d) else float(np.min(m.bounding_box_oriented.primitive.extents))


def voxel_cells_for(m: trimesh.Trimesh, voxel_cells: tuple[int, ...] = VOXEL_CELLS) -> tuple[int, ...]:
    """``voxel_cells``, then (when finer) the resolution that puts ``VOXELS_PER_FEATURE``
    voxels across the smallest feature, bounded by ``VOXEL_MAX_CELLS``."""
    need = int(np.ceil(VOXELS_PER_FEATURE * float(m.extents.max()) / max(smallest_feature_m(m), COINCIDENT_M)))
    need = min(need, VOXEL_MAX_CELLS)
    return tuple(voxel_cells) + ((need,) if need > max(voxel_cells) else ())


def load_mesh_file(path: Path) -> trimesh.Trimesh:
    """Load a mesh file as one unprocessed triangle mesh (vertices as written).

    Raises UnitRejected: empty file, unsupported suffix, unreadable content, no triangles.
    """
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise UnitRejected(f"unsupported format: {path.suffix or path.name}")
    if path.stat().st_size == 0:
        raise UnitRejected(f"empty file: {path.name}")

    try:
        loaded, _ = read_mesh(path)  # COLLADA: the file's <unit> and <up_axis> applied
    except ImportError:  # a declared dependency missing: a broken install, not bad input
        raise
    except Exception as exc:  # trimesh raises many types for junk input
        raise UnitRejected(f"unreadable mesh: {path.name}: {type(exc).__name__}: {str(exc)[:120]}") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0 or len(loaded.vertices) == 0:
        raise UnitRejected(f"no geometry: {path.name} holds no triangles")
    return loaded


def apply_scale(mesh: trimesh.Trimesh, scale: np.ndarray | float, T: np.ndarray | None = None) -> trimesh.Trimesh:
    """Copy of ``mesh`` with vertices multiplied per axis by ``scale`` (3,) and then moved by ``T`` (4, 4)."""
    v = np.asarray(mesh.vertices, dtype=np.float64) * np.asarray(scale, dtype=np.float64)
    if T is not None:
        v = v @ T[:3, :3].T + T[:3, 3]
    out = trimesh.Trimesh(v, np.asarray(mesh.faces), process=False)
    if T is not None and np.linalg.det(T[:3, :3]) < 0 or np.prod(np.sign(scale)) < 0:
        out.invert()
    return out


def nonmanifold_edges(faces: np.ndarray) -> np.ndarray:
    """(k, 2) sorted vertex pairs of the edges used by more than two of ``faces`` (F, 3)."""
    f = np.asarray(faces, dtype=np.int64)
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    uniq, counts = np.unique(edges, axis=0, return_counts=True)
    return uniq[counts > 2]


def _shells_at_manifold_edges(m: trimesh.Trimesh) -> list[np.ndarray]:
    """Face index arrays of the patches of ``m`` connected through edges used by exactly two faces."""
    edges = m.edges_sorted
    _, inverse, counts = np.unique(edges, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    ok = counts[inverse] == 2
    order = np.argsort(inverse[ok], kind="stable")
    faces_of = m.edges_face[ok][order].reshape(-1, 2)
    n = len(m.faces)
    graph = coo_matrix((np.ones(len(faces_of)), (faces_of[:, 0], faces_of[:, 1])), shape=(n, n))
    n_comp, labels = connected_components(graph, directed=False)
    return [np.flatnonzero(labels == c) for c in range(n_comp)]


def _surface_voxels(m: trimesh.Trimesh, pitch: float, max_levels: int = 10,
                    chunk_points: int = 4_000_000) -> trimesh.voxel.VoxelGrid:
    """The voxels (side ``pitch``, m; centres on the grid ``k * pitch`` of ``m``'s frame) that
    ``m``'s surface passes through, as trimesh's ``voxelized`` finds them: points on every face
    no farther apart than ``pitch / 2``, each rounded to its voxel. The points are a barycentric
    grid of 2^k divisions per face (k from the face's longest edge, at most ``max_levels``),
    written straight into a dense grid: trimesh subdivides the whole mesh and de-duplicates its
    vertices at every level, 15-20x slower on a 30 cm book at 1.3 mm pitch."""
    tri = np.asarray(m.vertices, dtype=np.float64)[np.asarray(m.faces, dtype=np.int64)]  # (F, 3 corners, xyz)
    corners = tri.reshape(-1, 3)
    lo = np.round(corners.min(axis=0) / pitch).astype(np.int64)  # rounding is monotone: a face's extremes are corners
    hi = np.round(corners.max(axis=0) / pitch).astype(np.int64)
    grid = np.zeros(tuple(hi - lo + 1), dtype=bool)
    longest = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
    ratio = np.maximum(longest / (0.5 * pitch), 1.0)
    levels = np.minimum(np.ceil(np.log2(ratio)).astype(np.int64), max_levels)
    for k in np.unique(levels):
        n = 1 << int(k)
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        inside = i + j <= n
        a, b = i[inside] / n, j[inside] / n
        weights = np.stack([1.0 - a - b, a, b], axis=1)  # (P, 3 corners)
        faces = tri[levels == k]
        per = max(1, chunk_points // len(weights))
        for s in range(0, len(faces), per):
            points = np.einsum("pc,fcx->fpx", weights, faces[s:s + per]).reshape(-1, 3)
            idx = np.round(points / pitch).astype(np.int64) - lo
            grid[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    return trimesh.voxel.VoxelGrid(trimesh.voxel.encoding.DenseEncoding(grid),
                                   transform=trimesh.transformations.scale_and_translate(scale=pitch,
                                                                                        translate=lo * pitch))


def _voxel_remesh(m: trimesh.Trimesh, cells: int) -> trimesh.Trimesh | None:
    """A closed 2-manifold surface of the solid that ``m`` (any closed-looking surface)
    encloses, from its filled voxel grid (``cells`` voxels along the longest extent),
    meshed by manifold3d's level set. None if nothing is enclosed."""
    import manifold3d

    pitch = float(m.extents.max()) / cells
    surface = _surface_voxels(m, pitch)
    grid = surface.copy().fill()
    filled = np.asarray(grid.matrix, dtype=bool)
    if not filled.any() or filled.shape != surface.matrix.shape:
        return None
    # voxels touching the surface straddle it: the true surface lies between the
    # interior voxels and the outer boundary of the filled ones, so count them half
    occ = np.pad(0.5 * filled + 0.5 * (filled & ~np.asarray(surface.matrix, dtype=bool)), 2)
    field = ndimage.gaussian_filter(occ, 0.5) - 0.5  # > 0 inside
    T = np.asarray(grid.transform, dtype=np.float64)  # voxel index -> point (of the unpadded grid)
    origin = T[:3, 3] - 2 * pitch
    shape = np.array(field.shape) - 1

    nx, ny, nz = field.shape
    flat = field.ravel().tolist()  # pure-Python lookups: manifold3d calls this once per grid point
    ox, oy, oz = (float(c) for c in origin)
    inv = 1.0 / pitch
    sy, sx = nz, ny * nz

    def sdf(x: float, y: float, z: float) -> float:
        gx, gy, gz = (x - ox) * inv, (y - oy) * inv, (z - oz) * inv
        i, j, k = min(max(int(gx), 0), nx - 2), min(max(int(gy), 0), ny - 2), min(max(int(gz), 0), nz - 2)
        tx, ty, tz = gx - i, gy - j, gz - k  # the level-set box lies inside the grid
        b = i * sx + j * sy + k
        c00 = flat[b] * (1 - tz) + flat[b + 1] * tz
        c01 = flat[b + sy] * (1 - tz) + flat[b + sy + 1] * tz
        c10 = flat[b + sx] * (1 - tz) + flat[b + sx + 1] * tz
        c11 = flat[b + sx + sy] * (1 - tz) + flat[b + sx + sy + 1] * tz
        return (c00 * (1 - ty) + c01 * ty) * (1 - tx) + (c10 * (1 - ty) + c11 * ty) * tx

    lo = origin + 0.5 * pitch
    hi = origin + (shape - 0.5) * pitch
    solid = manifold3d.Manifold.level_set(sdf, [*lo, *hi], 1.5 * pitch)
    mesh = solid.to_mesh()
    v, f = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3], np.asarray(mesh.tri_verts, dtype=np.int64)
    return trimesh.Trimesh(v, f, process=False) if len(f) else None


def repair_nonmanifold(m: trimesh.Trimesh, max_voxel_volume_change: float = 0.02,
                       voxel_cells: tuple[int, ...] | None = None) -> tuple[trimesh.Trimesh, list[str]]:
    """Make a surface with edges shared by more than two faces a closed 2-manifold solid.

    m: merged, degenerate-free triangle mesh (metres, source frame). 1) split it into
    the patches joined by manifold edges (so each bad edge gets one copy per patch);
    close small holes of each patch; patches that stay open or enclose no volume are
    fins/sheets and dropped; 2) unite the closed shells with manifold3d (touching or
    overlapping shells become one solid). 3) Last resort: voxel re-meshing, accepted
    only if the enclosed volume changes by at most ``max_voxel_volume_change`` (fraction),
    at each of ``voxel_cells`` resolutions (voxels along the longest extent) in turn
    (None: ``voxel_cells_for`` -- 64, 128, then one picked from the smallest feature).
    Returns (repaired mesh, notes); raises UnitRejected (``non-manifold: …``) if no
    repair gives a solid.
    """
    n_bad = len(nonmanifold_edges(m.faces))
    what = f"{n_bad} edges shared by more than two faces"
    shells, dropped_faces, dropped_area = [], 0, 0.0
    for idx in _shells_at_manifold_edges(m):
        part = m.submesh([idx], append=True, repair=False)
        part = trimesh.Trimesh(part.vertices, part.faces, process=False)
        if not part.is_watertight:
            trimesh.repair.fill_holes(part)
        if part.is_watertight:
            trimesh.repair.fix_winding(part)
            trimesh.repair.fix_inversion(part)
        if part.is_watertight and len(nonmanifold_edges(part.faces)) == 0 and part.volume > MIN_SHELL_VOLUME_M3:
            shells.append(part)
        else:
            dropped_faces += len(idx)
            dropped_area += float(part.area)
    ref_volume = abs(float(m.volume))
    solid = None
    union_error = ""
    if shells:
        try:
            solid = shells[0] if len(shells) == 1 else trimesh.boolean.union(shells, engine="manifold")
        except Exception as exc:  # manifold3d refuses some inputs: the reason is kept, the voxel fallback follows
            union_error = f"; the union of {len(shells)} shells failed ({type(exc).__name__}: {exc})"
            solid = None
        if solid is not None and not (solid.is_watertight and solid.volume > 0):
            solid = None
    if solid is not None:
        notes = [f"{REPAIR_PREFIX}non-manifold ({what}): separated into {len(shells)} closed shell(s)"
                 + (" and united with manifold3d" if len(shells) > 1 else "")
                 + f", volume {float(solid.volume):.6g} m^3"]
        if dropped_faces:
            notes.append(f"{REPAIR_PREFIX}dropped {dropped_faces} faces of open sheets/fins at non-manifold edges "
                         f"(area {dropped_area:.3g} m^2, no volume)")
        return solid, notes
    if ref_volume <= 0:
        raise UnitRejected(f"non-manifold: {what}; no closed shell after separating at them and no enclosed "
                           f"volume to re-mesh{union_error}")
    tried = []
    for cells in voxel_cells if voxel_cells is not None else voxel_cells_for(m):
        vox = _voxel_remesh(m, cells)
        if vox is None or not vox.is_watertight:
            tried.append(f"{cells} voxels: no closed surface")
            continue
        change = float(vox.volume) / ref_volume - 1.0
        if abs(change) <= max_voxel_volume_change:
            return vox, [f"{REPAIR_PREFIX}non-manifold ({what}): voxel re-meshed at {cells} voxels across "
                         f"(pitch {float(m.extents.max()) / cells * 1000:.3g} mm), volume change {100 * change:+.2f} %"]
        tried.append(f"{cells} voxels: volume change {100 * change:+.1f} %")
    raise UnitRejected(f"non-manifold: {what}; repair failed (no closed shells{union_error}; voxel re-meshing "
                       f"{'; '.join(tried)}, limit {100 * max_voxel_volume_change:g} %)")


def to_manifold(m: trimesh.Trimesh):
    """``m`` (a closed 2-manifold surface) as a ``manifold3d.Manifold`` (float32 vertices)."""
    import manifold3d

    return manifold3d.Manifold(manifold3d.Mesh(vert_properties=np.asarray(m.vertices, dtype=np.float32),
                                               tri_verts=np.asarray(m.faces, dtype=np.uint32)))


def solid_wall(m: trimesh.Trimesh, thickness_m: float) -> tuple[trimesh.Trimesh, str]:
    """A closed solid for a surface with open parts (metres, the surface's frame).

    Watertight components stay as they are; each open component (a single-sided surface:
    a cup wall, a box of sheets) becomes a wall ``thickness_m`` thick with the surface as
    its mid-surface: per face, the convex hull of the face moved by ± thickness/2 along
    the vertex normals (``manifold3d.Manifold.hull_points``); all united with manifold3d.
    Returns (solid, repair note with the open edges and the volume).
    Raises UnitRejected (``not watertight``) if no closed solid results."""
    import manifold3d

    _, counts = np.unique(m.edges_sorted, axis=0, return_counts=True)
    n_open = int((counts == 1).sum())
    parts, n_walled = [], 0
    half = 0.5 * thickness_m
    for comp in m.split(only_watertight=False):
        if comp.is_watertight and comp.volume > 0:
            parts.append(to_manifold(comp))
            continue
        n_walled += 1
        v = np.asarray(comp.vertices, dtype=np.float64)
        vn = np.asarray(comp.vertex_normals, dtype=np.float64)
        outer, inner = v + half * vn, v - half * vn
        for f in np.asarray(comp.faces):
            parts.append(manifold3d.Manifold.hull_points(np.concatenate([outer[f], inner[f]])))
    solid = manifold3d.Manifold.batch_boolean(parts, manifold3d.OpType.Add) if parts else None
    out = None
    if solid is not None and not solid.is_empty():
        mm = solid.to_mesh()
        out = trimesh.Trimesh(np.asarray(mm.vert_properties, dtype=np.float64)[:, :3],
                              np.asarray(mm.tri_verts, dtype=np.int64), process=False)
    if out is None or not out.is_watertight or out.volume <= 0:
        raise UnitRejected(f"not watertight: {n_open} open boundary edges; a {1000 * thickness_m:g} mm wall "
                           "gave no closed solid")
    return out, (f"{REPAIR_PREFIX}open surface ({n_open} open boundary edges, {n_walled} open part(s)) made a solid "
                 f"wall {1000 * thickness_m:g} mm thick, volume {float(out.volume):.6g} m^3 (rendered mesh unchanged)")


def clean_mesh(mesh: trimesh.Trimesh, require_watertight: bool = True, max_voxel_volume_change: float = 0.02,
               allow_open: bool = False) -> tuple[trimesh.Trimesh, list[str]]:
    """Clean and repair a raw triangle mesh.

    Steps: reject NaN/inf; merge duplicate vertices (ignoring UV/normal seams); drop
    degenerate, duplicate and unreferenced elements; repair non-manifold edges
    (``repair_nonmanifold``); fill holes; make winding and normals consistent (outward).
    With ``require_watertight=False`` (the source supplies collision pieces) non-manifold
    and open meshes pass with a note; with ``allow_open`` non-manifold edges are repaired
    but a surface left open passes (preparation gives it a wall, ``solid_wall``). Returns (clean mesh, notes). Raises UnitRejected
    (see module docstring).
    """
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    if not np.isfinite(v).all():
        raise UnitRejected(f"non-finite vertices: {int((~np.isfinite(v)).any(axis=1).sum())} with NaN/inf coordinates")
    ext = np.ptp(v, axis=0) if len(v) else np.zeros(3)
    if ext.min() <= FLAT_EXTENT_RATIO * max(float(ext.max()), NORM_FLOOR):
        raise UnitRejected(f"zero volume: flat mesh, extents {np.round(ext, 6).tolist()}")
    notes: list[str] = []
    m = trimesh.Trimesh(v, f, process=False)
    m.merge_vertices(merge_tex=True, merge_norm=True)
    n0 = len(m.faces)
    m.update_faces(m.nondegenerate_faces(height=DEGENERATE_FACE_HEIGHT_M))
    m.update_faces(m.unique_faces())
    m.remove_unreferenced_vertices()
    if len(m.faces) < n0:
        notes.append(f"dropped {n0 - len(m.faces)} degenerate/duplicate faces")
    if len(m.faces) < 4:
        raise UnitRejected(f"zero volume: only {len(m.faces)} valid faces")
    n_bad = len(nonmanifold_edges(m.faces))
    if n_bad and require_watertight:
        m, repair_notes = repair_nonmanifold(m, max_voxel_volume_change)
        notes += repair_notes
    elif n_bad:  # tolerated for a visual-only mesh: the source's collision pieces are the solid
        notes.append(f"visual mesh non-manifold ({n_bad} edges)")
    if not m.is_watertight:
        trimesh.repair.fill_holes(m)
        if m.is_watertight:
            notes.append("filled holes")
    before = np.asarray(m.faces).copy()
    trimesh.repair.fix_winding(m)
    trimesh.repair.fix_inversion(m, multibody=True)
    if require_watertight and len(before) == len(m.faces):
        flipped = int((np.asarray(m.faces) != before).any(axis=1).sum())
        if flipped:
            notes.append(f"{REPAIR_PREFIX}winding made consistent and outward ({flipped} of {len(before)} faces flipped)")
    if require_watertight and not allow_open and not m.is_watertight:
        _, counts = np.unique(m.edges_sorted, axis=0, return_counts=True)
        n_open = int((counts == 1).sum())
        raise UnitRejected(f"not watertight: {n_open} open boundary edges remain after hole filling")
    return m, notes


def validate_extent(mesh: trimesh.Trimesh, min_extent_m: float, max_extent_m: float) -> None:
    """Reject meshes whose size shows wrong units or degenerate geometry.

    mesh extents in metres (after scaling). Raises UnitRejected: ``zero volume``,
    ``too large`` (e.g. a mm model declared as m), ``too small``.
    """
    ext = np.asarray(mesh.extents, dtype=np.float64)
    if ext.min() <= FLAT_EXTENT_RATIO * max(ext.max(), NORM_FLOOR):
        raise UnitRejected(f"zero volume: flat mesh, extents {np.round(ext, 6).tolist()} m")
    if ext.max() > max_extent_m:
        raise UnitRejected(f"too large: {ext.max():.3g} m extent > {max_extent_m} m (wrong units? mm declared as m)")
    if ext.max() < min_extent_m:
        raise UnitRejected(f"too small: {ext.max():.3g} m extent < {min_extent_m} m (wrong units?)")
    if mesh.is_watertight and abs(mesh.volume) < ZERO_VOLUME_M3:
        raise UnitRejected("zero volume: enclosed volume is 0")
