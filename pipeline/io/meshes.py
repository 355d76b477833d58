"""Reading third-party mesh files as the tools that made them meant them.

One reader for objects and furniture. What trimesh leaves out is applied here:

- COLLADA (``.dae``): read through ``pycollada`` (a declared dependency); the file's
  ``<asset><unit meter=…>`` scales coordinates to metres and ``<asset><up_axis>``
  (``X_UP``/``Y_UP``/``Z_UP``, COLLADA's default is ``Y_UP``) is rotated onto +z.
  trimesh applies neither (PLATFORM_NOTES).
- Other formats carry no units: metres, z up, unless the caller says otherwise.

A caller's explicit ``unit_factor`` / ``up_axis`` (a manifest field that was given)
override what the file declares. ``MeshUnits`` reports what was applied, for notes.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

__all__ = ["MeshUnits", "UP_ROTATIONS", "collada_asset", "read_mesh", "up_rotation"]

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
