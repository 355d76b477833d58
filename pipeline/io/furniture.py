"""Furniture files: annotation JSON, OBJ meshes, URDF, manifests, user meshes and Gazebo SDF models.

Paired writers/readers; no pickle. Outputs are deterministic: JSON with sorted keys and
fixed separators, OBJ with fixed-precision numbers, URDF from a fixed template.
"""

from __future__ import annotations

import json
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh
import yaml

from homegrasp.pipeline.io.meshes import MESH_SUFFIXES, UP_ROTATIONS, read_mesh
from homegrasp.pipeline.io.ros_packages import package_search_path, resolve_package_uri
from homegrasp.schemas.conventions import quat_to_matrix
from homegrasp.schemas.furniture import BoxSpec, FurnitureAnnotation, FurnitureManifest, FurnitureManifestFile

ANNOTATION_FILE = "annotation.json"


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

FURNITURE_OBJ_FORMAT = ".6f"  # coordinates of a furniture unit's visual.obj / collision.obj (write_obj)


def _rpy_matrix(pose: list[float]) -> np.ndarray:
    x, y, z, r, p, yaw = (pose + [0.0] * 6)[:6]
    T = trimesh.transformations.euler_matrix(r, p, yaw, "sxyz")
    T[:3, 3] = (x, y, z)
    return T


def _sdf_pose(elem) -> np.ndarray:
    """(4, 4) of an element's ``<pose>`` (x y z roll pitch yaw) relative to its parent frame."""
    node = elem.find("pose")
    return _rpy_matrix([float(v) for v in node.text.split()]) if node is not None and node.text else np.eye(4)


GAZEBO_MODEL_PATH_VARS = ("GAZEBO_MODEL_PATH", "GZ_SIM_RESOURCE_PATH", "IGN_GAZEBO_RESOURCE_PATH")
GAZEBO_RESOURCE_PATH_VARS = ("GAZEBO_RESOURCE_PATH",)
MAX_INCLUDE_DEPTH = 8
SDF_SUFFIXES = (".sdf", ".world")


def model_search_path(model_path: tuple[str, ...] = (), manifest_dir: Path | None = None,
                      environ: dict[str, str] | None = None) -> tuple[Path, ...]:
    """The configured folders to look in for ``model://NAME`` (each holds model folders), in
    order: ``model_path`` (config ``furniture.model_path``), the ``GAZEBO_MODEL_PATH`` /
    ``GZ_SIM_RESOURCE_PATH`` environment variables, then ``manifest_dir`` and its parents.
    ``resolve_uri`` tries the folders around the SDF itself before these (``_model_bases``)."""
    env = os.environ if environ is None else environ
    out: list[Path] = [Path(p) for p in model_path]
    for var in GAZEBO_MODEL_PATH_VARS + GAZEBO_RESOURCE_PATH_VARS:
        out += [Path(p) for p in env.get(var, "").split(os.pathsep) if p]
    if manifest_dir is not None:
        d = Path(manifest_dir).resolve()
        out += [d, *d.parents]
    seen, uniq = set(), []
    for p in out:
        if p not in seen:
            seen.add(p)
            uniq.append(p)
    return tuple(uniq)


def _model_bases(sdf_dir: Path, search: tuple[Path, ...]) -> list[Path]:
    """Folders that may hold model folders for ``model://``: the SDF's folder's parent and its
    parents (a model inside its model path), ``search``, then ``models/`` next to the SDF's
    folder and its parents (where ROS packages such as pal_gazebo_worlds export their models)."""
    up = [sdf_dir.parent, *sdf_dir.parent.parents]
    return up + list(search) + [d / "models" for d in [sdf_dir, *sdf_dir.parents]]


def resolve_uri(uri: str, sdf_dir: Path, search: tuple[Path, ...]) -> Path:
    """The file a Gazebo SDF ``<uri>`` names.

    ``model://NAME/rest`` (also ``model:///NAME``): ``<dir>/NAME/rest`` for the first
    ``dir`` of ``_model_bases``: the SDF's model folder's parent and its parents, then
    ``search``, then ``models/`` folders beside the SDF's folder and its parents.
    ``package://PKG/rest``: ``rest`` in ROS package PKG, found on ``search`` and the ROS
    package path (``ros_packages.package_search_path``).
    ``file:///abs`` and ``/abs``: that path. ``file://rel`` and ``rel``: relative to the
    SDF's folder, its parents, then ``search`` (how AWS RoboMaker's
    ``file://models/<model>/...`` resolves from the world's package). Raises
    FileNotFoundError naming the URI and the folders tried.
    """
    sdf_dir = Path(sdf_dir)
    text = uri.strip()
    if text.startswith("package://"):
        path = resolve_package_uri(text, package_search_path(tuple(str(s) for s in search)))
        if path.is_file():
            return path
        raise FileNotFoundError(f"mesh not found: {uri} (no file {path})")
    if text.startswith("model://"):
        rel = text[len("model://"):].lstrip("/")
        bases = _model_bases(sdf_dir, search)
    else:
        rel = text[len("file://"):] if text.startswith("file://") else text
        if rel.startswith("/"):
            if Path(rel).is_file():
                return Path(rel)
            raise FileNotFoundError(f"mesh not found: {uri}")
        bases = [sdf_dir, *sdf_dir.parents, *search]
    for base in bases:
        cand = base / rel
        if cand.is_file():
            return cand
    raise FileNotFoundError(f"mesh not found: {uri} (model path has {len(bases)} folders; "
                            "set furniture.model_path or GAZEBO_MODEL_PATH)")


def model_sdf_file(model_dir: Path) -> Path:
    """The SDF of a Gazebo model folder: the newest ``<sdf version=…>`` of its model.config,
    else ``model.sdf``. Raises FileNotFoundError."""
    model_dir = Path(model_dir)
    config = model_dir / "model.config"
    if config.is_file():
        try:
            entries = ET.parse(config).getroot().findall("sdf")
        except ET.ParseError:
            entries = []

        def version(e) -> tuple[int, ...]:
            try:
                return tuple(int(x) for x in (e.get("version") or "0").split("."))
            except ValueError:
                return (0,)

        for e in sorted(entries, key=version, reverse=True):
            if e.text and (model_dir / e.text.strip()).is_file():
                return model_dir / e.text.strip()
    if (model_dir / "model.sdf").is_file():
        return model_dir / "model.sdf"
    raise FileNotFoundError(f"no SDF in model folder {model_dir.name} (model.config / model.sdf)")


def _floats(elem, tag: str, n: int | None = None) -> list[float]:
    node = elem.find(tag)
    if node is None or not node.text:
        raise ValueError(f"<{elem.tag}> without <{tag}>")
    vals = [float(v) for v in node.text.split()]
    if n is not None and len(vals) != n:
        raise ValueError(f"<{tag}> needs {n} numbers, got {node.text.strip()!r}")
    return vals


@dataclass
class SdfModel:
    """Geometry of a Gazebo SDF model in its model frame (metres, z up): collision and
    visual parts as meshes, and notes saying what was read (units, scales, skipped parts)."""

    collision: list[trimesh.Trimesh] = field(default_factory=list)
    visual: list[trimesh.Trimesh] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)

    def mesh(self, kind: str) -> trimesh.Trimesh:
        parts = self.collision if kind == "collision" else self.visual
        return trimesh.util.concatenate(parts) if parts else trimesh.Trimesh()


def _geometry(geom, sdf_dir: Path, search: tuple[Path, ...], unit_factor, up_axis, out: SdfModel, kind: str,
              name: str) -> trimesh.Trimesh | None:
    if (box := geom.find("box")) is not None:
        m = trimesh.creation.box(extents=_floats(box, "size", 3))
        prim = "box"
    elif (cyl := geom.find("cylinder")) is not None:
        m = trimesh.creation.cylinder(radius=_floats(cyl, "radius", 1)[0], height=_floats(cyl, "length", 1)[0],
                                      sections=32)
        prim = "cylinder"
    elif (cap := geom.find("capsule")) is not None:
        m = trimesh.creation.capsule(height=_floats(cap, "length", 1)[0], radius=_floats(cap, "radius", 1)[0])
        prim = "capsule"
    elif (sph := geom.find("sphere")) is not None:
        m = trimesh.creation.icosphere(subdivisions=3, radius=_floats(sph, "radius", 1)[0])
        prim = "sphere"
    elif (ell := geom.find("ellipsoid")) is not None:
        m = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
        m.apply_scale(_floats(ell, "radii", 3))
        prim = "ellipsoid"
    elif (mesh := geom.find("mesh")) is not None:
        uri_node = mesh.find("uri")
        if uri_node is None or not (uri_node.text or "").strip():
            raise ValueError(f"{kind} {name!r}: <mesh> without <uri>")
        uri = uri_node.text.strip()
        path = resolve_uri(uri, sdf_dir, search)
        if path.suffix.lower() not in MESH_SUFFIXES:
            raise ValueError(f"{kind} {name!r}: unsupported mesh format {path.suffix}")
        m, units = read_mesh(path, unit_factor, up_axis)
        if mesh.find("submesh") is not None:
            out.notes.append(f"{kind} {name!r}: <submesh> ignored, whole mesh used")
        scale = [1.0, 1.0, 1.0]
        if (sc := mesh.find("scale")) is not None and (sc.text or "").strip():
            scale = [float(v) for v in sc.text.split()]
        if scale != [1.0, 1.0, 1.0]:
            m = trimesh.Trimesh(np.asarray(m.vertices) * np.asarray(scale), np.asarray(m.faces), process=False)
            if np.prod(np.sign(scale)) < 0:
                m.invert()
        out.notes.append(f"{kind} {uri}: {units.describe()}, scale {' '.join(f'{s:g}' for s in scale)}")
        prim = "mesh"
    else:
        other = [c.tag for c in geom]
        out.notes.append(f"{kind} {name!r}: geometry {other} not used")
        return None
    key = f"{kind}_{prim}"
    out.counts[key] = out.counts.get(key, 0) + 1
    return m


def _read_model(model, T_parent: np.ndarray, sdf_dir: Path, search: tuple[Path, ...], unit_factor, up_axis,
                out: SdfModel, depth: int, pose_override: np.ndarray | None = None) -> None:
    T_world_model = T_parent @ (pose_override if pose_override is not None else _sdf_pose(model))
    for link in model.findall("link"):
        out.counts["links"] = out.counts.get("links", 0) + 1
        T_link = T_world_model @ _sdf_pose(link)
        for kind in ("collision", "visual"):
            for elem in link.findall(kind):
                geom = elem.find("geometry")
                if geom is None:
                    continue
                name = elem.get("name", "")
                try:
                    m = _geometry(geom, sdf_dir, search, unit_factor, up_axis, out, kind, name)
                except FileNotFoundError as exc:
                    if kind == "collision":
                        raise
                    out.notes.append(f"visual {name!r} skipped: {exc}")  # Gazebo renders the rest
                    continue
                if m is None or len(m.faces) == 0:
                    continue
                m = m.copy()
                m.apply_transform(T_link @ _sdf_pose(elem))
                (out.collision if kind == "collision" else out.visual).append(m)
    for nested in model.findall("model"):
        out.counts["nested_models"] = out.counts.get("nested_models", 0) + 1
        _read_model(nested, T_world_model, sdf_dir, search, unit_factor, up_axis, out, depth + 1)
    for inc in model.findall("include"):
        _read_include(inc, T_world_model, sdf_dir, search, unit_factor, up_axis, out, depth + 1)


def _read_include(inc, T_parent: np.ndarray, sdf_dir: Path, search: tuple[Path, ...], unit_factor, up_axis,
                  out: SdfModel, depth: int) -> None:
    if depth > MAX_INCLUDE_DEPTH:
        raise ValueError(f"<include> nested deeper than {MAX_INCLUDE_DEPTH} (a cycle?)")
    uri_node = inc.find("uri")
    if uri_node is None or not (uri_node.text or "").strip():
        raise ValueError("<include> without <uri>")
    uri = uri_node.text.strip().rstrip("/")
    if uri.startswith("model://"):
        name = uri[len("model://"):].lstrip("/")
        bases = _model_bases(sdf_dir, search)
        model_dir = next((b / name for b in bases if (b / name).is_dir()), None)
    else:
        p = Path(uri[len("file://"):] if uri.startswith("file://") else uri)
        model_dir = p if p.is_absolute() else next((b / p for b in [sdf_dir, *sdf_dir.parents, *search]
                                                    if (b / p).is_dir()), None)
    if model_dir is None or not model_dir.is_dir():
        raise FileNotFoundError(f"included model not found: {uri} (set furniture.model_path or GAZEBO_MODEL_PATH)")
    inc_sdf = model_sdf_file(model_dir)
    root = ET.parse(inc_sdf).getroot()
    model = root.find("model")
    if model is None:
        raise ValueError(f"included {uri}: {inc_sdf.name} holds no <model>")
    out.counts["includes"] = out.counts.get("includes", 0) + 1
    out.notes.append(f"included {uri}")
    pose = _sdf_pose(inc) if inc.find("pose") is not None else None
    _read_model(model, T_parent, inc_sdf.parent, search, unit_factor, up_axis, out, depth, pose_override=pose)


def _world_entries(world) -> list[tuple[str, object]]:
    """(name, element) of a world's ``<model>`` and ``<include>`` entries; an include is
    named by its ``<name>``, else by its model URI's last part."""
    out = []
    for elem in world:
        if elem.tag == "model":
            out.append((elem.get("name", ""), elem))
        elif elem.tag == "include":
            name = (elem.findtext("name") or "").strip()
            if not name:
                name = (elem.findtext("uri") or "").strip().rstrip("/").rsplit("/", 1)[-1]
            out.append((name, elem))
    return out


def load_sdf_model(path: Path, search: tuple[Path, ...] = (), unit_factor: float | None = None,
                   up_axis: str | None = None, model_name: str | None = None) -> SdfModel:
    """A Gazebo SDF model read as Gazebo reads it: every link (pose in the model frame),
    every collision and visual (pose in the link frame; box, cylinder, capsule, sphere,
    ellipsoid or mesh with ``<scale>``), nested ``<model>`` and ``<include>`` (an
    include's ``<pose>`` replaces the included model's own pose). Mesh URIs resolve
    with ``resolve_uri`` against ``search`` (``model_search_path``). Meshes get their
    file's units/up axis (COLLADA ``<unit>``/``<up_axis>``) unless ``unit_factor`` /
    ``up_axis`` override them; SDF numbers are metres. Model frame, metres, z up.

    An SDF world: the ``<model>`` or ``<include>`` named ``model_name`` (needed unless
    the world holds exactly one), in its own model frame (its pose in the world is
    dropped: a unit stands at the scene origin).

    Raises FileNotFoundError (a collision mesh or an included model missing) and
    ValueError (not an SDF model, malformed geometry, no such model in the world).
    """
    path = Path(path)
    root = ET.parse(path).getroot()
    out = SdfModel()
    world = root.find("world")
    model = root.find("model")
    if model is None and world is not None:
        entries = [(n, e) for n, e in _world_entries(world) if n not in ("ground_plane", "sun")]
        names = [n for n, _ in entries]
        if model_name is None and len(entries) != 1:
            raise ValueError(f"{path.name} is an SDF world with {len(entries)} models: name one in the manifest "
                             f"(model: …) of {names[:20]}")
        chosen = [e for n, e in entries if model_name is None or n == model_name]
        if not chosen:
            raise ValueError(f"{path.name}: no model {model_name!r} in the world (it has {names[:20]})")
        elem = chosen[0]
        out.notes.append(f"world {path.name}: model {model_name or names[0]!r}, its world pose dropped")
        if elem.tag == "include":
            inc = ET.fromstring(ET.tostring(elem))
            for pose in inc.findall("pose"):
                inc.remove(pose)
            _read_include(inc, np.eye(4), path.parent, tuple(search), unit_factor, up_axis, out, 1)
        else:
            _read_model(elem, np.eye(4), path.parent, tuple(search), unit_factor, up_axis, out, 0,
                        pose_override=np.eye(4))
        return out
    if model is None:
        raise ValueError(f"{path.name} holds no <model>")
    if model_name is not None and model.get("name") != model_name:
        raise ValueError(f"{path.name} holds model {model.get('name')!r}, not {model_name!r}")
    _read_model(model, np.eye(4), path.parent, tuple(search), unit_factor, up_axis, out, 0)
    return out


_UP = UP_ROTATIONS


@dataclass
class FurnitureGeometry:
    """A user furniture source in metres, z up, not yet centred: collision (what objects
    rest on, what workspaces come from) and visual (what renders) as (V, 3) float64 /
    (F, 3) int64, plus notes on units, scales and fallbacks applied."""

    collision_vertices: np.ndarray
    collision_faces: np.ndarray
    visual_vertices: np.ndarray
    visual_faces: np.ndarray
    notes: list[str]
    unit_factor: float
    up_axis: str


def load_furniture_geometry(path: Path, unit_factor: float | None = None, up_axis: str | None = None,
                            search: tuple[Path, ...] = (), model_name: str | None = None) -> FurnitureGeometry:
    """A user mesh or Gazebo SDF model as collision + visual geometry (metres, z up).

    Meshes: one mesh is both. ``unit_factor`` / ``up_axis`` (manifest fields, None when
    not given) override what a file declares. SDF (``.sdf``/``.world``; ``model_name``
    picks a world's model): see ``load_sdf_model``; without a visual, the collision
    geometry renders (noted). Raises FileNotFoundError / ValueError.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"furniture mesh not found: {path.name}")
    if path.suffix.lower() in SDF_SUFFIXES:
        model = load_sdf_model(path, search, unit_factor, up_axis, model_name)
        col, vis = model.mesh("collision"), model.mesh("visual")
        notes = list(model.notes)
        notes.insert(0, "sdf: " + ", ".join(f"{k} {v}" for k, v in sorted(model.counts.items())))
        if len(vis.faces) == 0:
            vis = col
            notes.append("no visual geometry: the collision geometry renders")
        f = unit_factor if unit_factor is not None else 1.0
        u = up_axis or "z"
    else:
        col, units = read_mesh(path, unit_factor, up_axis)
        vis = col
        notes = [f"{path.name}: {units.describe()}"]
        f, u = units.unit_factor, units.up_axis
    return FurnitureGeometry(np.asarray(col.vertices, dtype=np.float64), np.asarray(col.faces, dtype=np.int64).reshape(-1, 3),
                             np.asarray(vis.vertices, dtype=np.float64), np.asarray(vis.faces, dtype=np.int64).reshape(-1, 3),
                             notes, float(f), u)


# ---------------------------------------------------------------- manifests


def read_manifest_file(path: Path) -> list[tuple[FurnitureManifest, Path]]:
    """A manifest YAML (``units: [...]`` or a single unit mapping) -> [(manifest, resolved mesh path)]."""
    path = Path(path)
    data = yaml.safe_load(path.read_text()) or {}
    units = FurnitureManifestFile.model_validate(data).units if "units" in data else (FurnitureManifest.model_validate(data),)
    return [(m, (path.parent / m.path)) for m in units]


# ---------------------------------------------------------------- URDF


def _origin(b: BoxSpec) -> str:
    R = quat_to_matrix(np.asarray(b.quat_wxyz))
    r, p, y = trimesh.transformations.euler_from_matrix(R, "sxyz")
    px, py, pz = b.position
    return f'<origin xyz="{px:.6f} {py:.6f} {pz:.6f}" rpy="{r:.6f} {p:.6f} {y:.6f}"/>'


def _box(b: BoxSpec, tag: str) -> str:
    sx, sy, sz = b.size
    return f'    <{tag}>{_origin(b)}<geometry><box size="{sx:.6f} {sy:.6f} {sz:.6f}"/></geometry></{tag}>'


def write_furniture_urdf(path: Path, name: str, visual_file: str, boxes: tuple[BoxSpec, ...], walls: tuple[BoxSpec, ...],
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
