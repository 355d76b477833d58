"""Folders of user mesh files for the ingestion tests (written with the project's one OBJ writer)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from homegrasp.pipeline.io.meshes import write_obj


def write_meshes(folder: Path, meshes: dict[str, trimesh.Trimesh | tuple[np.ndarray, np.ndarray]]) -> Path:
    """Write ``<folder>/<name>.obj`` for each mesh (a Trimesh or (vertices, faces)); returns the folder."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for name, mesh in meshes.items():
        v, f = (mesh.vertices, mesh.faces) if isinstance(mesh, trimesh.Trimesh) else mesh
        write_obj(folder / f"{name}.obj", [(np.asarray(v), np.asarray(f))])
    return folder
