"""Files of prepared objects and their grasp tables (paired write_*/read_*).

An ``objects.prepare`` unit directory holds ``record.json`` (``ObjectRecord``),
``object.urdf``, ``visual.obj``, ``collision.obj`` (one ``o`` block per hull) and
``hulls.npz`` (vertices + offsets). An ``objects.grasps`` unit directory holds the Zarr
group ``grasps`` (``schemas.objects.GRASP_TABLE_LAYOUT``). Object frame everywhere:
origin at the centre of mass, metres.
"""

from __future__ import annotations

import json
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from homegrasp.pipeline.io.meshes import read_obj
from homegrasp.pipeline.io.zarr_groups import read_arrays, read_group, write_group
from homegrasp.schemas.objects import GRASP_TABLE_LAYOUT, GraspSummary, ObjectRecord

__all__ = ["read_source_mass", "write_object", "read_object", "read_visual_mesh", "write_hulls", "read_hulls", "write_object_urdf",
           "GraspTable", "write_grasps", "read_grasps", "GRASPS_GROUP"]

GRASPS_GROUP = "grasps"


def read_source_mass(path: Path) -> float | None:
    """The mass (kg) a URDF (``link/inertial/mass@value``, first link) or an SDF
    (``model/link/inertial/mass`` text, first link) states; None if it states none or
    the file is neither. Raises ValueError for an unparsable file or a non-positive mass."""
    root = ET.parse(path).getroot()
    if root.tag == "robot":
        elem = root.find("link/inertial/mass")
        text = elem.get("value") if elem is not None else None
    elif root.tag == "sdf":
        elem = root.find("model/link/inertial/mass")
        text = elem.text if elem is not None else None
    else:
        return None
    if text is None or not text.strip():
        return None
    mass = float(text)
    if not mass > 0:
        raise ValueError(f"{path.name}: mass {mass} is not positive")
    return mass


def write_object(unit_dir: Path, record: ObjectRecord) -> Path:
    """Write ``record.json`` (sorted keys, stable float repr) into ``unit_dir``."""
    path = Path(unit_dir) / "record.json"
    path.write_text(json.dumps(record.model_dump(mode="json"), sort_keys=True, indent=1) + "\n")
    return path


def read_object(unit_dir: Path) -> ObjectRecord:
    """The ``ObjectRecord`` of an ``objects.prepare`` unit directory."""
    return ObjectRecord.model_validate_json((Path(unit_dir) / "record.json").read_text())


def read_visual_mesh(unit_dir: Path):
    """The prepared visual mesh of an ``objects.prepare`` unit as a ``trimesh.Trimesh``
    (object frame, m, unscaled), vertices and faces exactly as written (no processing)."""
    rec = read_object(unit_dir)
    v, f = read_obj(Path(unit_dir) / rec.files.visual)
    return trimesh.Trimesh(v, f, process=False)


def write_hulls(path: Path, hulls: list[np.ndarray]) -> None:
    """hulls: list of (k_i, 3) float64 vertex arrays (object frame, m) -> ``hulls.npz``
    with ``vertices`` (sum k_i, 3) float64 and ``offsets`` (n + 1,) int64. Also the format
    of the CoACD cache entries: written to a temporary name and renamed, so a concurrent
    reader never sees a partial file; the parent directory is created."""
    path = Path(path)
    offsets = np.concatenate([[0], np.cumsum([len(h) for h in hulls])]).astype(np.int64)
    vertices = np.concatenate([np.asarray(h, dtype=np.float64) for h in hulls]) if hulls else np.zeros((0, 3))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.npz")
    np.savez(tmp, vertices=vertices, offsets=offsets)
    os.replace(tmp, path)


def read_hulls(path: Path, scale: float = 1.0) -> list[np.ndarray]:
    """Hull vertex arrays (k_i, 3) float64 (object frame, m) of ``hulls.npz`` (a file or a
    unit directory), multiplied by ``scale`` (e.g. a scene's drop scale)."""
    path = Path(path)
    if path.is_dir():
        path = path / "hulls.npz"
    with np.load(path, allow_pickle=False) as data:
        v, off = data["vertices"] * float(scale), data["offsets"]
    return [v[a:b].copy() for a, b in zip(off[:-1], off[1:])]


def write_object_urdf(path: Path, name: str, mass_kg: float, inertia: np.ndarray, visual_file: str, collision_file: str,
               lateral_friction: float, rolling_friction: float, spinning_friction: float,
               rgba: tuple[float, float, float, float] = (0.7, 0.7, 0.7, 1.0)) -> None:
    """A one-link URDF whose link frame is the object frame (COM at the origin), visual =
    ``visual_file``, collision = ``collision_file`` (pybullet splits its ``o`` blocks into
    convex shapes), friction in the ``<contact>`` block. inertia: (3, 3) kg m² about the COM."""
    I = np.asarray(inertia, dtype=np.float64)
    g = lambda x: f"{float(x):.9g}"  # noqa: E731
    text = f"""<?xml version="1.0"?>
<robot name="{name}">
  <link name="object">
    <contact>
      <lateral_friction value="{g(lateral_friction)}"/>
      <rolling_friction value="{g(rolling_friction)}"/>
      <spinning_friction value="{g(spinning_friction)}"/>
    </contact>
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="{g(mass_kg)}"/>
      <inertia ixx="{g(I[0, 0])}" ixy="{g(I[0, 1])}" ixz="{g(I[0, 2])}" iyy="{g(I[1, 1])}" iyz="{g(I[1, 2])}" izz="{g(I[2, 2])}"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="{visual_file}" scale="1 1 1"/></geometry>
      <material name="object"><color rgba="{' '.join(g(c) for c in rgba)}"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="{collision_file}" scale="1 1 1"/></geometry>
    </collision>
  </link>
</robot>
"""
    Path(path).write_text(text)


@dataclass(frozen=True)
class GraspTable:
    """Grasps of one object (object frame, m). N rows.

    contacts (N, 2, 3) f64; width (N,) f64; eps_fc (N,) f64; T_obj_tcp (N, 4, 4) f64 at
    omega = 0; collision_free (N,) uint16 bit k = orientation omega_k collision-free.
    """

    object_id: str
    contacts: np.ndarray
    width: np.ndarray
    eps_fc: np.ndarray
    T_obj_tcp: np.ndarray
    collision_free: np.ndarray
    summary: GraspSummary

    def __len__(self) -> int:
        return len(self.width)


def write_grasps(unit_dir: Path, table: GraspTable) -> Path:
    """Write the Zarr group ``<unit_dir>/grasps`` (layout ``GRASP_TABLE_LAYOUT``)."""
    path = Path(unit_dir) / GRASPS_GROUP
    arrays = {"contacts": table.contacts, "width": table.width, "eps_fc": table.eps_fc,
              "T_obj_tcp": table.T_obj_tcp, "collision_free": table.collision_free}
    write_group(path, GRASP_TABLE_LAYOUT, arrays, attrs=table.summary.model_dump(mode="json"))
    return path


def read_grasps(unit_dir: Path) -> GraspTable:
    """The ``GraspTable`` of an ``objects.grasps`` unit directory (or of its ``grasps`` group)."""
    path = Path(unit_dir)
    if path.name != GRASPS_GROUP:
        path = path / GRASPS_GROUP
    group = read_group(path)
    names = [a.name for a in GRASP_TABLE_LAYOUT.arrays]
    arr = read_arrays(group, names)
    summary = GraspSummary.model_validate(dict(group.attrs))
    return GraspTable(object_id=summary.object_id, contacts=np.asarray(arr["contacts"], dtype=np.float64),
                      width=np.asarray(arr["width"], dtype=np.float64), eps_fc=np.asarray(arr["eps_fc"], dtype=np.float64),
                      T_obj_tcp=np.asarray(arr["T_obj_tcp"], dtype=np.float64),
                      collision_free=np.asarray(arr["collision_free"], dtype=np.uint16), summary=summary)
