"""In-memory description of a settled scene, shared by drop, grasp testing and projection.

Pure data, no pybullet handles: any stage can rebuild its own physics world or
collision world from it. Frames: world z up, the furniture stands at the origin on
the floor plane z = 0. Object frame = the prepared mesh frame, origin at the centre
of mass (so pybullet's base pose is T_world_obj). All geometry here is already
multiplied by the instance's drop-time scale s.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class FurnitureModel:
    """A static furniture unit (mass 0), walls included."""

    furniture_id: str
    urdf_path: Path
    box_sizes: np.ndarray            # (B, 3) full extents of each collision box (m)
    T_world_box: np.ndarray          # (B, 4, 4) pose of each box centre in the world
    mesh_vertices: np.ndarray | None = None  # (V, 3) world; external furniture: exact triangle mesh
    mesh_faces: np.ndarray | None = None     # (F, 3) int
    wall_box_mask: np.ndarray | None = None  # (B,) bool, True for walls


@dataclass(frozen=True)
class PlacedObject:
    """One settled object instance."""

    instance: int                    # 0..n-1; segmentation value is 3 + instance
    object_id: str
    urdf_path: Path                  # the prepared (unscaled) URDF; load with globalScaling=scale
    scale: float                     # drop-time scale s
    T_world_obj: np.ndarray          # (4, 4) settled pose
    hulls: tuple[np.ndarray, ...]    # convex hull vertex arrays (k_i, 3), object frame, scaled by s
    mass_kg: float = 0.1             # of the scaled instance
    workspace_index: int = -1


@dataclass(frozen=True)
class SettledScene:
    scene_id: str
    furniture: FurnitureModel
    objects: tuple[PlacedObject, ...]
    floor_z: float = 0.0
    notes: tuple[str, ...] = field(default_factory=tuple)
