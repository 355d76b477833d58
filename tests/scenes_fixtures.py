"""Small real scenes for the scenes tests: a box table and box objects written as URDF.

Built in a temporary directory by each test (no meshes copied into the repo).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from shapely import contains_xy
from shapely.geometry import Polygon

from homegrasp.stages.scenes.scene_drop import CandidateObject
from homegrasp.stages.sim.scene_model import FurnitureModel

TABLE_SIZE = (0.8, 0.6, 0.7)  # a solid block: top surface at z = 0.7


def box_urdf(name: str, size, mass: float) -> str:
    sx, sy, sz = size
    inertia = [mass / 12.0 * (sy**2 + sz**2), mass / 12.0 * (sx**2 + sz**2), mass / 12.0 * (sx**2 + sy**2)]
    geom = f'<geometry><box size="{sx} {sy} {sz}"/></geometry>'
    return (f'<?xml version="1.0"?><robot name="{name}"><link name="base">'
            f'<inertial><origin xyz="0 0 0"/><mass value="{mass}"/>'
            f'<inertia ixx="{inertia[0]}" iyy="{inertia[1]}" izz="{inertia[2]}" ixy="0" ixz="0" iyz="0"/></inertial>'
            f'<visual><origin xyz="0 0 0"/>{geom}</visual>'
            f'<collision><origin xyz="0 0 0"/>{geom}</collision></link></robot>')


def box_vertices(size) -> np.ndarray:
    s = np.asarray(size, dtype=np.float64) / 2.0
    return np.array([[x, y, z] for x in (-s[0], s[0]) for y in (-s[1], s[1]) for z in (-s[2], s[2])])


def table(tmp: Path, size=TABLE_SIZE) -> FurnitureModel:
    """A solid box table centred at the origin, standing on the floor."""
    tmp.mkdir(parents=True, exist_ok=True)
    sx, sy, sz = size
    geom = f'<geometry><box size="{sx} {sy} {sz}"/></geometry>'
    urdf = (f'<?xml version="1.0"?><robot name="table"><link name="base">'
            f'<inertial><origin xyz="0 0 0"/><mass value="0"/><inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/></inertial>'
            f'<visual><origin xyz="0 0 {sz / 2}"/>{geom}</visual>'
            f'<collision><origin xyz="0 0 {sz / 2}"/>{geom}</collision></link></robot>')
    path = tmp / "table.urdf"
    path.write_text(urdf)
    T = np.eye(4)
    T[2, 3] = sz / 2
    return FurnitureModel(furniture_id="test-table", urdf_path=path, box_sizes=np.array([size]),
                          T_world_box=T[None], wall_box_mask=np.array([False]))


class TableTop:
    """Workspace helpers of the box table (one workspace: its top, shrunk by ``margin``)."""

    def __init__(self, size=TABLE_SIZE, margin: float = 0.05):
        sx, sy, sz = size
        self.height = sz
        self.polygon = Polygon([(-sx / 2, -sy / 2), (sx / 2, -sy / 2), (sx / 2, sy / 2), (-sx / 2, sy / 2)])
        self.inner = (sx / 2 - margin, sy / 2 - margin)

    def sample_position(self, rng: np.random.Generator) -> tuple[int, np.ndarray]:
        x = rng.uniform(-self.inner[0], self.inner[0])
        y = rng.uniform(-self.inner[1], self.inner[1])
        return 0, np.array([x, y, self.height])

    def contains(self, index: int, points_xy: np.ndarray) -> np.ndarray:
        p = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
        return contains_xy(self.polygon, p[:, 0], p[:, 1])


def cube_object(tmp: Path, name: str, edge: float, mass: float = 0.1) -> CandidateObject:
    tmp.mkdir(parents=True, exist_ok=True)
    path = tmp / f"{name}.urdf"
    path.write_text(box_urdf(name, (edge, edge, edge), mass))
    return CandidateObject(object_id=name, urdf_path=path, hulls=(box_vertices((edge, edge, edge)),), mass_kg=mass)
