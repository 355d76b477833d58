"""Load, clean, repair and validate object meshes (SPEC §2 step 1).

Every problem is a ``UnitRejected`` with a specific reason, so one broken file never
stops a run. Reasons (prefixes are stable, tests match them):

- ``empty file``, ``unreadable mesh``, ``no geometry``, ``unsupported format``
- ``non-finite vertices``            NaN/inf coordinates
- ``non-manifold``                   edges shared by more than two faces
- ``not watertight``                 open after hole filling (and no source hulls)
- ``zero volume``                    flat or degenerate
- ``too large`` / ``too small``      extent outside the configured range (wrong units)
- ``urdf``                           a URDF without a usable mesh, or a missing mesh file

Frames: meshes stay in their source frame (scaled); recentring is done by preparation.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from pipeline.stage import UnitRejected

MESH_SUFFIXES = (".obj", ".stl", ".ply", ".glb", ".gltf", ".dae", ".off")


@dataclass(frozen=True)
class UrdfMeshRef:
    """A mesh referenced by a URDF link: absolute path at run time, per-axis scale (3,),
    and the (4, 4) origin of the geometry in the link frame."""

    path: Path
    scale: np.ndarray
    T_link_geom: np.ndarray


def _origin(elem) -> np.ndarray:
    T = np.eye(4)
    org = elem.find("origin") if elem is not None else None
    if org is not None:
        xyz = np.array([float(v) for v in org.get("xyz", "0 0 0").split()])
        rpy = [float(v) for v in org.get("rpy", "0 0 0").split()]
        T = trimesh.transformations.euler_matrix(*rpy, axes="sxyz")
        T[:3, 3] = xyz
    return T


def read_urdf_meshes(path: Path) -> tuple[UrdfMeshRef | None, UrdfMeshRef | None]:
    """(visual, collision) mesh references of the first link of a URDF.

    Raises UnitRejected for unparsable URDFs, no mesh at all, or a missing mesh file.
    """
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise UnitRejected(f"urdf: cannot parse {path.name}: {exc}") from None
    link = root.find("link")
    if link is None:
        raise UnitRejected(f"urdf: {path.name} has no link")

    def ref(tag: str) -> UrdfMeshRef | None:
        elem = link.find(tag)
        mesh = elem.find("geometry/mesh") if elem is not None else None
        if mesh is None or not mesh.get("filename"):
            return None
        fname = mesh.get("filename").removeprefix("package://")
        p = (path.parent / fname).resolve()
        if not p.is_file():
            raise UnitRejected(f"urdf: {tag} mesh file missing: {fname}")
        scale = np.array([float(v) for v in mesh.get("scale", "1 1 1").split()], dtype=np.float64)
        if scale.shape != (3,):
            scale = np.full(3, float(scale.ravel()[0]))
        return UrdfMeshRef(path=p, scale=scale, T_link_geom=_origin(elem))

    visual, collision = ref("visual"), ref("collision")
    if visual is None and collision is None:
        raise UnitRejected(f"urdf: {path.name} references no mesh")
    return visual, collision


def load_mesh_file(path: Path) -> trimesh.Trimesh:
    """Load a mesh file as one unprocessed triangle mesh (vertices as written).

    Raises UnitRejected: empty file, unsupported suffix, unreadable content, no triangles.
    """
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise UnitRejected(f"unsupported format: {path.suffix or path.name}")
    if path.stat().st_size == 0:
        raise UnitRejected(f"empty file: {path.name}")
    try:
        loaded = trimesh.load(str(path), force="mesh", process=False, skip_materials=True)
    except Exception as exc:  # trimesh raises many types for junk input
        raise UnitRejected(f"unreadable mesh: {path.name}: {type(exc).__name__}: {str(exc)[:120]}") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0 or len(loaded.vertices) == 0:
        raise UnitRejected(f"no geometry: {path.name} holds no triangles")
    return loaded


def load_obj_pieces(path: Path) -> list[np.ndarray] | None:
    """The vertex sets of the ``o``/``g`` blocks of an OBJ, or None if it has fewer than two
    blocks or is not an OBJ. Used to detect collision meshes that already are convex pieces."""
    if path.suffix.lower() != ".obj":
        return None
    verts: list[list[float]] = []
    blocks: list[list[int]] = []
    current: set[int] | None = None
    for line in path.read_text(errors="replace").splitlines():
        if line.startswith("v "):
            verts.append([float(x) for x in line.split()[1:4]])
        elif line.startswith(("o ", "g ")):
            current = set()
            blocks.append(current)  # type: ignore[arg-type]
        elif line.startswith("f "):
            if current is None:
                current = set()
                blocks.append(current)  # type: ignore[arg-type]
            for tok in line.split()[1:]:
                i = int(tok.split("/")[0])
                current.add(i - 1 if i > 0 else len(verts) + i)
    v = np.asarray(verts, dtype=np.float64)
    pieces = [v[sorted(b)] for b in blocks if len(b) >= 4]
    return pieces if len(pieces) >= 2 else None


def apply_scale(mesh: trimesh.Trimesh, scale: np.ndarray | float, T: np.ndarray | None = None) -> trimesh.Trimesh:
    """Copy of ``mesh`` with vertices multiplied per axis by ``scale`` (3,) and then moved by ``T`` (4, 4)."""
    v = np.asarray(mesh.vertices, dtype=np.float64) * np.asarray(scale, dtype=np.float64)
    if T is not None:
        v = v @ T[:3, :3].T + T[:3, 3]
    out = trimesh.Trimesh(v, np.asarray(mesh.faces), process=False)
    if T is not None and np.linalg.det(T[:3, :3]) < 0 or np.prod(np.sign(scale)) < 0:
        out.invert()
    return out


def clean_mesh(mesh: trimesh.Trimesh, require_watertight: bool = True) -> tuple[trimesh.Trimesh, list[str]]:
    """Clean and repair a raw triangle mesh.

    Steps: reject NaN/inf; merge duplicate vertices (ignoring UV/normal seams); drop
    degenerate, duplicate and unreferenced elements; reject non-manifold edges; fill
    holes; make winding and normals consistent (outward). With ``require_watertight=False``
    (the source supplies collision pieces) non-manifold and open meshes pass with a note.
    Returns (clean mesh, notes). Raises UnitRejected (see module docstring).
    """
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    if not np.isfinite(v).all():
        raise UnitRejected(f"non-finite vertices: {int((~np.isfinite(v)).any(axis=1).sum())} with NaN/inf coordinates")
    ext = np.ptp(v, axis=0) if len(v) else np.zeros(3)
    if ext.min() <= 1e-6 * max(float(ext.max()), 1e-12):
        raise UnitRejected(f"zero volume: flat mesh, extents {np.round(ext, 6).tolist()}")
    notes: list[str] = []
    m = trimesh.Trimesh(v, f, process=False)
    m.merge_vertices(merge_tex=True, merge_norm=True)
    n0 = len(m.faces)
    m.update_faces(m.nondegenerate_faces(height=1e-12))
    m.update_faces(m.unique_faces())
    m.remove_unreferenced_vertices()
    if len(m.faces) < n0:
        notes.append(f"dropped {n0 - len(m.faces)} degenerate/duplicate faces")
    if len(m.faces) < 4:
        raise UnitRejected(f"zero volume: only {len(m.faces)} valid faces")
    # an edge used by more than two faces cannot bound a solid: no repair makes it one
    edges = np.sort(m.edges, axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    n_bad = int((counts > 2).sum())
    if n_bad and require_watertight:
        raise UnitRejected(f"non-manifold: {n_bad} edges shared by more than two faces")
    if n_bad:  # tolerated for a visual-only mesh: the source's collision pieces are the solid
        notes.append(f"visual mesh non-manifold ({n_bad} edges)")
    if not m.is_watertight:
        trimesh.repair.fill_holes(m)
        if m.is_watertight:
            notes.append("filled holes")
    trimesh.repair.fix_winding(m)
    trimesh.repair.fix_inversion(m, multibody=True)
    if require_watertight and not m.is_watertight:
        n_open = int((counts == 1).sum())
        raise UnitRejected(f"not watertight: {n_open} open boundary edges remain after hole filling")
    return m, notes


def validate_extent(mesh: trimesh.Trimesh, min_extent_m: float, max_extent_m: float) -> None:
    """Reject meshes whose size shows wrong units or degenerate geometry.

    mesh extents in metres (after scaling). Raises UnitRejected: ``zero volume``,
    ``too large`` (e.g. a mm model declared as m), ``too small``.
    """
    ext = np.asarray(mesh.extents, dtype=np.float64)
    if ext.min() <= 1e-6 * max(ext.max(), 1e-12):
        raise UnitRejected(f"zero volume: flat mesh, extents {np.round(ext, 6).tolist()} m")
    if ext.max() > max_extent_m:
        raise UnitRejected(f"too large: {ext.max():.3g} m extent > {max_extent_m} m (wrong units? mm declared as m)")
    if ext.max() < min_extent_m:
        raise UnitRejected(f"too small: {ext.max():.3g} m extent < {min_extent_m} m (wrong units?)")
    if mesh.is_watertight and abs(mesh.volume) < 1e-12:
        raise UnitRejected("zero volume: enclosed volume is 0")
