"""Asymmetric test objects prepared by the real ``objects.prepare`` stage.

The pybullet_data duck, bunny and torus (inertia tensors with large off-diagonal terms:
pybullet's principal-axes frame differs from the mesh frame by 35.6°, 9.3° and 16.5°),
a procedural mug, and -- when ``../shared/data`` is present -- the OCRTOC household
meshes. Manifests are written into the caller's temporary directory; nothing is copied
into the repository.
"""

from __future__ import annotations

from pathlib import Path

import yaml

PYBULLET_FILES = {"duck": "duck_vhacd.urdf", "bunny": "bunny.obj", "torus": "torus/torus_textured.obj"}
PYBULLET_FACTORS = {"bunny": 0.06, "torus": 0.06}
MUG = "004-mug"
OCRTOC_DIR = "objects/ocrtoc"
PROCEDURAL_OTHERS = ["*-box", "*-can", "*-bottle", "*-cup", "*-bowl", "*-plate", "*-tube", "*-tool"]


def write_manifests(folder: Path, shared_data: Path | None = None, ocrtoc_names: list[str] | None = None) -> list[str]:
    """Write the object-set manifests into ``folder``; returns their paths for ``objects.sets``.

    Every object is in the train split. ``ocrtoc_names`` restricts the OCRTOC set (None: all).
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    sets = {
        "asym": {"name": "asym", "source": {"kind": "pybullet_data", "files": PYBULLET_FILES},
                 "scale": {"rule": "factor", "factor": 1.0, "factors": PYBULLET_FACTORS},
                 "mass": {"rule": "density", "density": 400.0},
                 "split": {"rule": "explicit", "train": sorted(PYBULLET_FILES)}},
        "pmug": {"name": "pmug", "source": {"kind": "builtin", "generator": "procedural-household", "count": 5},
                 "scale": {"rule": "keep"}, "mass": {"rule": "density", "density": 500.0},
                 "exclude": PROCEDURAL_OTHERS, "split": {"rule": "explicit", "train": [MUG]}},
    }
    if shared_data is not None and (Path(shared_data) / OCRTOC_DIR).is_dir():
        root = (Path(shared_data) / OCRTOC_DIR).resolve()
        names = sorted(p.parent.name for p in root.glob("*/model.urdf"))
        keep = names if ocrtoc_names is None else [n for n in names if n in ocrtoc_names]
        sets["ocrtoc"] = {"name": "ocrtoc", "root": str(root),
                          "source": {"kind": "dir", "glob": "*/model.urdf", "name_from": "parent"},
                          "scale": {"rule": "keep"}, "mass": {"rule": "density", "density": 500.0},
                          "exclude": [n for n in names if n not in keep],
                          "split": {"rule": "explicit", "train": keep}}
    paths = []
    for name, data in sets.items():
        path = folder / f"{name}.yaml"
        path.write_text(yaml.safe_dump(data, sort_keys=True))
        paths.append(str(path))
    return paths
