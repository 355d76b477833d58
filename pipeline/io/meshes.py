"""Reading third-party mesh files as the tools that made them meant them.

One reader for objects and furniture (``read_mesh``), and the one Wavefront OBJ writer
and parser of the project (``write_obj`` / ``read_obj`` / ``read_obj_pieces``: trimesh's
exporter writes other bytes, and the prepared files must stay byte-stable). What
trimesh leaves out is applied here:

- COLLADA (``.dae``): read through ``pycollada`` (a declared dependency); the file's
  ``<asset><unit meter=…>`` scales coordinates to metres and ``<asset><up_axis>``
  (``X_UP``/``Y_UP``/``Z_UP``, COLLADA's default is ``Y_UP``) is rotated onto +z.
  trimesh applies neither (PLATFORM_NOTES).
- Other formats carry no units: metres, z up, unless the caller says otherwise.

A caller's explicit ``unit_factor`` / ``up_axis`` (a manifest field that was given)
override what the file declares. ``MeshUnits`` reports what was applied, for notes.
"""

from __future__ import annotations

import hashlib
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from homegrasp.pipeline.stage import UnitRejected

__all__ = ["MeshUnits", "UP_ROTATIONS", "collada_asset", "read_mesh", "up_rotation", "write_obj", "read_obj",
           "read_obj_pieces", "files_sha256", "UrdfMeshRef", "read_urdf_meshes", "MESH_SUFFIXES"]

# The mesh file formats read_mesh loads (objects and furniture alike), lower-case.
MESH_SUFFIXES = (".obj", ".stl", ".ply", ".glb", ".gltf", ".dae", ".off")

# R maps source coordinates to z-up coordinates (v_zup = R @ v_src) for the named source up axis.
UP_ROTATIONS: dict[str, np.ndarray] = {
    "z": np.eye(3), "-z": np.diag([1.0, -1.0, -1.0]),
    "y": np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]]), "-y": np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]]),
    "x": np.array([[0, 0, -1.0], [0, 1.0, 0], [1.0, 0, 0]]), "-x": np.array([[0, 0, 1.0], [0, 1.0, 0], [-1.0, 0, 0]]),
}
_COLLADA_UP = {"X_UP": "x", "Y_UP": "y", "Z_UP": "z"}


def up_rotation(up_axis: str) -> np.ndarray:
    """(3, 3) rotation taking the source axis ``up_axis`` ('x', '-y', ...) onto +z."""
    return UP_ROTATIONS[up_axis]


@dataclass(frozen=True)
class MeshUnits:
    """What was applied to a file's coordinates: metres per file unit, the source up
    axis, and where each came from ('file', 'manifest' or 'default')."""

    unit_factor: float
    up_axis: str
    unit_from: str
    up_from: str

    def describe(self) -> str:
        return (f"unit {self.unit_factor:g} m ({self.unit_from}), up {self.up_axis} ({self.up_from})")


def collada_asset(path: Path) -> tuple[float | None, str | None]:
    """(metres per unit, up axis 'x'|'y'|'z') declared by a COLLADA file's ``<asset>``;
    None for what it does not declare. Reads only the XML header element (no geometry)."""
    unit = up = None
    try:
        for _, elem in ET.iterparse(str(path), events=("end",)):
            tag = elem.tag.rsplit("}", 1)[-1]
            if tag == "unit" and unit is None and elem.get("meter"):
                unit = float(elem.get("meter"))
            elif tag == "up_axis" and up is None and elem.text:
                up = _COLLADA_UP.get(elem.text.strip().upper())
            elif tag == "asset":
                break
    except (ET.ParseError, ValueError):
        return None, None
    return unit, up


def _load_collada(path: Path) -> trimesh.Trimesh:
    try:
        import collada  # noqa: F401  (trimesh's COLLADA reader needs it)
    except ImportError as exc:  # declared dependency: a broken install, not bad input
        raise ImportError("reading COLLADA needs pycollada: pip install -e . (it is a dependency)") from exc
    return trimesh.load(str(path), force="mesh", process=False, skip_materials=True)


def read_mesh(path: Path, unit_factor: float | None = None, up_axis: str | None = None
              ) -> tuple[trimesh.Trimesh, MeshUnits]:
    """A mesh file as one unprocessed triangle mesh in metres, z up, plus what was applied.

    ``unit_factor`` / ``up_axis``: explicit overrides (None: the file's declaration for
    COLLADA, else 1.0 and 'z'). Scene graphs are flattened with their node transforms.
    Raises whatever the parser raises for unreadable content (callers map it to a rejection).
    """
    path = Path(path)
    declared_unit = declared_up = None
    if path.suffix.lower() == ".dae":
        declared_unit, declared_up = collada_asset(path)
        declared_up = declared_up or "y"  # COLLADA's default up axis
        loaded = _load_collada(path)
    else:
        loaded = trimesh.load(str(path), force="mesh", process=False, skip_materials=True)
    if not isinstance(loaded, trimesh.Trimesh):
        loaded = trimesh.Trimesh()
    if unit_factor is not None:
        factor, unit_from = float(unit_factor), "manifest"
    elif declared_unit is not None:
        factor, unit_from = declared_unit, "file"
    else:
        factor, unit_from = 1.0, "default"
    if up_axis is not None:
        up, up_from = up_axis, "manifest"
    elif declared_up is not None:
        up, up_from = declared_up, "file"
    else:
        up, up_from = "z", "default"
    v = np.asarray(loaded.vertices, dtype=np.float64)
    if factor != 1.0 or up != "z":
        v = (v * factor) @ up_rotation(up).T
        loaded = trimesh.Trimesh(v, np.asarray(loaded.faces), process=False)
    return loaded, MeshUnits(factor, up, unit_from, up_from)


# ---------------------------------------------------------------- Wavefront OBJ


def write_obj(path: Path, parts: list[tuple[np.ndarray, np.ndarray]], names: list[str] | None = None,
              header: str | None = None, float_format: str = ".9g") -> None:
    """Write (vertices (V, 3), faces (F, 3)) ``parts`` as one OBJ, 1-based faces.

    ``names``: one ``o <name>`` block per part (pybullet splits a collision OBJ's blocks
    into convex shapes); without them the parts follow each other unnamed. ``header``:
    a ``#`` comment line first. ``float_format``: of each coordinate (``.9g``; furniture
    files use ``.6f``).
    """
    lines = [f"# {header}"] if header else []
    base = 1
    for i, (v, f) in enumerate(parts):
        if names:
            lines.append(f"o {names[i]}")
        lines.extend("v " + " ".join(format(float(c), float_format) for c in p) for p in np.asarray(v, dtype=np.float64))
        lines.extend("f " + " ".join(str(int(k) + base) for k in tri) for tri in np.asarray(f, dtype=np.int64))
        base += len(v)
    Path(path).write_text("\n".join(lines) + "\n")


def _parse_obj(path: Path) -> tuple[np.ndarray, list[list[int]], list[int]]:
    """(vertices (V, 3) float64, faces as 0-based index lists, block of each face) of an OBJ.

    A block starts at each ``o``/``g`` line (faces before the first one form a block of
    their own); negative (relative) indices are resolved; texture/normal indices dropped."""
    verts: list[list[float]] = []
    faces: list[list[int]] = []
    block_of: list[int] = []
    n_blocks, current = 0, None
    for line in Path(path).read_text(errors="replace").splitlines():
        if line.startswith("v "):
            verts.append([float(x) for x in line.split()[1:4]])
        elif line.startswith(("o ", "g ")):
            current, n_blocks = n_blocks, n_blocks + 1
        elif line.startswith("f "):
            if current is None:
                current, n_blocks = n_blocks, n_blocks + 1
            idx = [int(tok.split("/")[0]) for tok in line.split()[1:]]
            faces.append([i - 1 if i > 0 else len(verts) + i for i in idx])
            block_of.append(current)
    return np.array(verts, dtype=np.float64).reshape(-1, 3), faces, block_of


def read_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """A triangle OBJ (as ``write_obj`` writes them) -> ((V, 3) float64, (F, 3) int64), all blocks."""
    v, faces, _ = _parse_obj(path)
    return v, np.array([f[:3] for f in faces], dtype=np.int64).reshape(-1, 3)


def read_obj_pieces(path: Path) -> list[np.ndarray] | None:
    """The vertex sets of the ``o``/``g`` blocks of an OBJ, or None if it has fewer than two
    blocks (of at least four vertices) or is not an OBJ. Used to detect collision meshes that
    already are convex pieces."""
    if Path(path).suffix.lower() != ".obj":
        return None
    v, faces, block_of = _parse_obj(path)
    blocks: dict[int, set[int]] = {}
    for f, b in zip(faces, block_of):
        blocks.setdefault(b, set()).update(f)
    pieces = [v[sorted(idx)] for _, idx in sorted(blocks.items()) if len(idx) >= 4]
    return pieces if len(pieces) >= 2 else None


def files_sha256(paths: list[Path]) -> str:
    """sha256 (hex) of the concatenated bytes of ``paths``: the content address of a source."""
    h = hashlib.sha256()
    for p in paths:
        h.update(Path(p).read_bytes())
    return h.hexdigest()


# ---------------------------------------------------------------- URDF mesh references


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
        filename = mesh.get("filename") if mesh is not None else None
        if mesh is None or not filename:
            return None
        fname = filename.removeprefix("package://")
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
