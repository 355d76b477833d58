"""Asymmetric test objects prepared by the real ``objects.prepare`` stage.

The pybullet_data duck, bunny and torus (inertia tensors with large off-diagonal terms:
pybullet's principal-axes frame differs from the mesh frame by 35.6°, 9.3° and 16.5°),
a procedural mug, and -- when ``../shared/data`` is present -- the OCRTOC household
meshes. Manifests are written into the caller's temporary directory; nothing is copied
into the repository.
"""

from __future__ import annotations

from pathlib import Path

from homegrasp.object_sets import write_set_manifests

PYBULLET_FILES = {"duck": "duck_vhacd.urdf", "bunny": "bunny.obj", "torus": "torus/torus_textured.obj"}
PYBULLET_FACTORS = {"bunny": 0.06, "torus": 0.06}
MUG = "004-mug"
OCRTOC_DIR = "objects/ocrtoc"
PROCEDURAL_OTHERS = ["*-box", "*-can", "*-bottle", "*-cup", "*-bowl", "*-plate", "*-tube", "*-tool"]


def write_manifests(folder: Path, shared_data: Path | None = None, ocrtoc_names: list[str] | None = None,
                    builtin: bool = True, ocrtoc_visual: bool = False) -> list[str]:
    """Write the object-set manifests into ``folder``; returns their paths for ``objects.sets``.

    Every object is in the train split. ``ocrtoc_names`` restricts the OCRTOC set (None: all);
    ``builtin=False`` leaves out the pybullet_data and procedural objects; ``ocrtoc_visual``
    reads the OCRTOC visual meshes alone (``*/textured.obj``: our CoACD decomposes them)
    instead of their URDFs with the shipped collision pieces.
    """
    sets = {
        "asym": {"name": "asym", "source": {"kind": "pybullet_data", "files": PYBULLET_FILES},
                 "scale": {"rule": "factor", "factor": 1.0, "factors": PYBULLET_FACTORS},
                 "mass": {"rule": "density", "density": 400.0},
                 "split": {"rule": "explicit", "train": sorted(PYBULLET_FILES)}},
        "pmug": {"name": "pmug", "source": {"kind": "builtin", "generator": "procedural-household", "count": 5},
                 "scale": {"rule": "keep"}, "mass": {"rule": "density", "density": 500.0},
                 "exclude": PROCEDURAL_OTHERS, "split": {"rule": "explicit", "train": [MUG]}},
    }
    if not builtin:
        sets.clear()
    if shared_data is not None and (Path(shared_data) / OCRTOC_DIR).is_dir():
        root = (Path(shared_data) / OCRTOC_DIR).resolve()
        glob = "*/textured.obj" if ocrtoc_visual else "*/model.urdf"
        names = sorted(p.parent.name for p in root.glob(glob))
        keep = names if ocrtoc_names is None else [n for n in names if n in ocrtoc_names]
        sets["ocrtoc"] = {"name": "ocrtoc", "root": str(root),
                          "source": {"kind": "dir", "glob": glob, "name_from": "parent"},
                          "scale": {"rule": "keep"}, "mass": {"rule": "density", "density": 500.0},
                          "exclude": [n for n in names if n not in keep],
                          "split": {"rule": "explicit", "train": keep}}
    return write_set_manifests(folder, sets)


def prepare(tmp: Path, shared_data: Path | None = None, stages: tuple[str, ...] = ("objects.prepare",),
            overrides: dict | None = None, ocrtoc_names: list[str] | None = None, builtin: bool = True,
            ocrtoc_visual: bool = False):
    """Run ``stages`` of the real engine on ``tmp/root`` for the asymmetric objects (tiny
    preset otherwise, no hull refinement unless ``overrides`` ask for it); returns (root,
    config). Fails when any unit failed."""
    from homegrasp.schemas.config import load_config

    from stage_runs import run_stages_for_test

    sets = write_manifests(Path(tmp) / "sets", shared_data, ocrtoc_names, builtin, ocrtoc_visual)
    # hulls as the sources give them (measured, not refined: CoACD on 20 scans would cost
    # minutes; tests/test_objects_hull_bound.py covers the refinement)
    data = {"objects": {"sets": sets, "max_per_set": None, "coacd_refine": []}}
    for key, value in (overrides or {}).items():
        data[key] = {**data.get(key, {}), **value}
    config = load_config("tiny", overrides=data)
    root = Path(tmp) / "root"
    report = run_stages_for_test(root, config, stages=list(stages))  # the test run's shared CoACD cache
    assert report.failed == 0, report
    return root, config


def candidates(root: Path) -> dict:
    """object id -> ``CandidateObject`` of every committed ``objects.prepare`` unit of ``root``."""
    import numpy as np

    from homegrasp.pipeline.io.objects import read_hulls, read_object
    from homegrasp.stages.scenes.scene_drop import CandidateObject

    out = {}
    for unit in sorted((Path(root) / "objects.prepare").iterdir()):
        if (unit / "record.json").is_file():
            rec = read_object(unit)
            out[rec.id] = CandidateObject(object_id=rec.id, urdf_path=unit / rec.files.urdf,
                                          hulls=tuple(np.asarray(h) for h in read_hulls(unit)), mass_kg=rec.mass_kg,
                                          friction=(rec.lateral_friction, rec.rolling_friction,
                                                    rec.spinning_friction))
    return out
