"""Furniture files: annotation JSON, OBJ meshes, URDF, manifests, user meshes and Gazebo SDF models.

Paired writers/readers; no pickle. Outputs are deterministic: JSON with sorted keys and
fixed separators, OBJ with fixed-precision numbers, URDF from a fixed template.
"""

from __future__ import annotations

import hashlib
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import trimesh
import yaml

from schemas.furniture import BoxSpec, FurnitureAnnotation, FurnitureManifest, FurnitureManifestFile

ANNOTATION_FILE = "annotation.json"
MESH_SUFFIXES = (".obj", ".stl", ".ply", ".glb", ".gltf", ".dae", ".off")


# ---------------------------------------------------------------- annotations


def annotation_json(ann: FurnitureAnnotation) -> str:
    """The canonical JSON text of an annotation (sorted keys, compact, trailing newline)."""
    return json.dumps(ann.model_dump(mode="json"), sort_keys=True, separators=(",", ":")) + "\n"


def write_annotation(path: Path, ann: FurnitureAnnotation) -> None:
    Path(path).write_text(annotation_json(ann))


def read_annotation(path: Path) -> FurnitureAnnotation:
    """Read ``path`` (an annotation.json, or a unit directory holding one)."""
    path = Path(path)
    if path.is_dir():
        path = path / ANNOTATION_FILE
    return FurnitureAnnotation.model_validate_json(path.read_text())


def read_annotations(directory: Path) -> list[FurnitureAnnotation]:
    """All annotations in a directory of ``<id>.json`` files or of ``<id>/annotation.json`` units, by id."""
    directory = Path(directory)
    files = sorted(directory.glob("*.json")) + sorted(directory.glob(f"*/{ANNOTATION_FILE}"))
    anns = [FurnitureAnnotation.model_validate_json(f.read_text()) for f in files]
    return sorted(anns, key=lambda a: a.id)


# ---------------------------------------------------------------- meshes


def write_obj(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """(V, 3) vertices (m) and (F, 3) int faces -> a plain OBJ (6 decimals, 1-based faces)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64) + 1
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in v] + [f"f {a} {b} {c}" for a, b, c in f]
    Path(path).write_text("\n".join(lines) + "\n")


def read_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """An OBJ written by write_obj -> ((V, 3) float64, (F, 3) int64)."""
    verts, faces = [], []
    for line in Path(path).read_text().splitlines():
        if line.startswith("v "):
            verts.append([float(x) for x in line.split()[1:4]])
        elif line.startswith("f "):
            faces.append([int(x.split("/")[0]) - 1 for x in line.split()[1:4]])
    return np.array(verts, dtype=np.float64).reshape(-1, 3), np.array(faces, dtype=np.int64).reshape(-1, 3)


def file_sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _rpy_matrix(pose: list[float]) -> np.ndarray:
    x, y, z, r, p, yaw = (pose + [0.0] * 6)[:6]
    T = trimesh.transformations.euler_matrix(r, p, yaw, "sxyz")
    T[:3, 3] = (x, y, z)
    return T


def _sdf_pose(elem) -> np.ndarray:
    node = elem.find("pose")
    return _rpy_matrix([float(v) for v in node.text.split()]) if node is not None and node.text else np.eye(4)


def load_sdf_collision(path: Path) -> trimesh.Trimesh:
    """The collision geometry of a Gazebo SDF model (boxes, cylinders, spheres, meshes) as one mesh.

    Mesh URIs ``model://<name>/<rest>`` resolve relative to the model directory's parent.
    Returns the geometry in the model frame, units as written (SDF: metres).
    """
    path = Path(path)
    root = ET.parse(path).getroot()
    parts: list[trimesh.Trimesh] = []
    for link in root.iter("link"):
        T_model_link = _sdf_pose(link)
        for col in link.findall("collision"):
            T = T_model_link @ _sdf_pose(col)
            geom = col.find("geometry")
            if geom is None:
                continue
            if (box := geom.find("box")) is not None:
                m = trimesh.creation.box(extents=[float(v) for v in box.find("size").text.split()])
            elif (cyl := geom.find("cylinder")) is not None:
                m = trimesh.creation.cylinder(radius=float(cyl.find("radius").text),
                                              height=float(cyl.find("length").text), sections=24)
            elif (sph := geom.find("sphere")) is not None:
                m = trimesh.creation.icosphere(subdivisions=2, radius=float(sph.find("radius").text))
            elif (mesh := geom.find("mesh")) is not None:
                uri = mesh.find("uri").text.strip()
                rel = uri.split("model://", 1)[1] if uri.startswith("model://") else uri
                mesh_path = (path.parent.parent / rel) if uri.startswith("model://") else (path.parent / rel)
                m = load_mesh_file(mesh_path)
                sc = mesh.find("scale")
                if sc is not None and sc.text:
                    m.apply_scale([float(v) for v in sc.text.split()])
            else:
                continue
            m.apply_transform(T)
            parts.append(m)
    if not parts:
        return trimesh.Trimesh()
    return trimesh.util.concatenate(parts)


def load_mesh_file(path: Path) -> trimesh.Trimesh:
    """Any mesh file trimesh reads (OBJ/STL/PLY/GLB/DAE...), scenes flattened into one mesh."""
    loaded = trimesh.load(Path(path), force="mesh", process=False)
    if not isinstance(loaded, trimesh.Trimesh):
        return trimesh.Trimesh()
    return loaded


_UP = {"z": np.eye(3), "-z": np.diag([1.0, -1.0, -1.0]),
       "y": np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]]), "-y": np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]]),
       "x": np.array([[0, 0, -1.0], [0, 1.0, 0], [1.0, 0, 0]]), "-x": np.array([[0, 0, 1.0], [0, 1.0, 0], [-1.0, 0, 0]])}


def load_furniture_source(path: Path, unit_factor: float, up_axis: str) -> tuple[np.ndarray, np.ndarray]:
    """A user mesh or SDF in metres, z up: ((V, 3) float64, (F, 3) int64), not yet centred.

    ``unit_factor`` multiplies coordinates (cm: 0.01, inch: 0.0254); ``up_axis`` names
    the source axis that points up (rotated onto +z).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"furniture mesh not found: {path.name}")
    mesh = load_sdf_collision(path) if path.suffix.lower() == ".sdf" else load_mesh_file(path)
    v = np.asarray(mesh.vertices, dtype=np.float64) * unit_factor
    R = _UP[up_axis]
    return v @ R.T, np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3)


# ---------------------------------------------------------------- manifests


def read_manifest_file(path: Path) -> list[tuple[FurnitureManifest, Path]]:
    """A manifest YAML (``units: [...]`` or a single unit mapping) -> [(manifest, resolved mesh path)]."""
    path = Path(path)
    data = yaml.safe_load(path.read_text()) or {}
    units = FurnitureManifestFile.model_validate(data).units if "units" in data else (FurnitureManifest.model_validate(data),)
    return [(m, (path.parent / m.path)) for m in units]


def write_manifest_file(path: Path, units: list[FurnitureManifest]) -> None:
    payload = {"units": [m.model_dump(mode="json", exclude_defaults=True) | {"id": m.id, "path": m.path} for m in units]}
    Path(path).write_text(yaml.safe_dump(payload, sort_keys=True))


# ---------------------------------------------------------------- URDF


def _origin(b: BoxSpec) -> str:
    from schemas.conventions import quat_to_matrix

    R = quat_to_matrix(np.asarray(b.quat_wxyz))
    r, p, y = trimesh.transformations.euler_from_matrix(R, "sxyz")
    px, py, pz = b.position
    return f'<origin xyz="{px:.6f} {py:.6f} {pz:.6f}" rpy="{r:.6f} {p:.6f} {y:.6f}"/>'


def _box(b: BoxSpec, tag: str) -> str:
    sx, sy, sz = b.size
    return f'    <{tag}>{_origin(b)}<geometry><box size="{sx:.6f} {sy:.6f} {sz:.6f}"/></geometry></{tag}>'


def write_urdf(path: Path, name: str, visual_file: str, boxes: tuple[BoxSpec, ...], walls: tuple[BoxSpec, ...],
               collision_mesh: str | None = None) -> None:
    """A static (mass 0) single-link URDF.

    Collision: the exact boxes, or (external units) the triangle mesh ``collision_mesh``
    marked concave so pybullet keeps it as a static triangle mesh instead of its hull;
    walls are extra boxes (visual and collision).
    """
    concave = ' concave="yes"' if collision_mesh else ""
    lines = ['<?xml version="1.0"?>', f'<robot name="{name}">', f'  <link name="base"{concave}>',
             '    <inertial><origin xyz="0 0 0"/><mass value="0"/>'
             '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>',
             f'    <visual><origin xyz="0 0 0"/><geometry><mesh filename="{visual_file}"/></geometry></visual>']
    if collision_mesh:
        lines.append(f'    <collision concave="yes"><origin xyz="0 0 0"/><geometry><mesh filename="{collision_mesh}"/>'
                     '</geometry></collision>')
    lines += [_box(b, "collision") for b in boxes]
    for w in walls:
        lines += [_box(w, "visual"), _box(w, "collision")]
    lines += ["  </link>", "</robot>"]
    Path(path).write_text("\n".join(lines) + "\n")
