"""Bad furniture input is rejected with a specific reason; user meshes and the dev furniture annotate."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh
import yaml

from homegrasp.pipeline.io.furniture import read_annotation
from homegrasp.pipeline.io.meshes import write_obj
from homegrasp.pipeline.stage import UnitRejected
from homegrasp.schemas.config import load_config
from homegrasp.schemas.furniture import FurnitureManifest, ProceduralSource, WallDecl
from homegrasp.stages.furniture import furniture_annotation as F

CFG = load_config("tiny").furniture
SRC = ProceduralSource(generator="test", params={})
DEV = Path(__file__).resolve().parents[2] / "shared" / "data" / "furniture" / "pal_gazebo_worlds" / "models"


def _annotate(mesh: trimesh.Trimesh, walls=()):
    return F.annotate("x", "table", "train", SRC, np.asarray(mesh.vertices), np.asarray(mesh.faces), (), walls, CFG)


def _table() -> trimesh.Trimesh:
    top = trimesh.creation.box((1.0, 0.6, 0.03), trimesh.transformations.translation_matrix((0, 0, 0.735)))
    leg = trimesh.creation.box((0.6, 0.3, 0.72), trimesh.transformations.translation_matrix((0, 0, 0.36)))
    return trimesh.util.concatenate([top, leg])


def test_no_horizontal_face():
    with pytest.raises(UnitRejected, match="no horizontal upward face"):
        _annotate(trimesh.creation.cone(radius=0.4, height=0.8))


def test_empty_mesh():
    with pytest.raises(UnitRejected, match="empty mesh"):
        _annotate(trimesh.Trimesh())


def test_fifty_metre_unit():
    with pytest.raises(UnitRejected, match="50.00 m tall.*wrong unit factor"):
        _annotate(trimesh.creation.box((10.0, 10.0, 50.0), trimesh.transformations.translation_matrix((0, 0, 25))))


def test_walls_on_all_sides():
    mesh = _table()
    walls = F.wall_boxes(np.asarray(mesh.vertices), tuple((s, 0.0) for s in ("back", "front", "left", "right")), CFG)
    with pytest.raises(UnitRejected, match="camera-origin region is empty"):
        _annotate(mesh, walls)
    # One wall only: fine.
    ann = _annotate(mesh, walls[:1])
    assert len(ann.workspaces) == 1 and abs(ann.workspaces[0].height - 0.75) < 1e-6 and ann.camera_cells


def test_bad_units_rejected_rest_completes(tmp_path):
    from stage_runs import run_stages_for_test

    good = _table()
    write_obj(tmp_path / "table_cm.obj", [(np.asarray(good.vertices) * 100.0, good.faces)])  # a mesh in cm
    units = [FurnitureManifest(id="cm-table", path="table_cm.obj", unit_factor=0.01, walls=(WallDecl(side="back"),)),
             FurnitureManifest(id="cm-as-m", path="table_cm.obj", unit_factor=1.0),
             FurnitureManifest(id="missing", path="nope.stl")]
    manifest = tmp_path / "manifest.yaml"
    manifest.write_text(yaml.safe_dump({"units": [u.model_dump(mode="json") for u in units]}))
    config = load_config("tiny", overrides={"furniture": {"n_tables": 1, "n_shelves": 1, "manifests": [str(manifest)]}})
    root = tmp_path / "root"
    run_stages_for_test(root, config, stages=[F.STAGE_NAME])
    done = sorted(p.parent.name for p in (root / F.STAGE_NAME).glob("*/annotation.json"))
    assert done == ["ext-cm-table", "shelf-000", "table-000"]
    ann = read_annotation(root / F.STAGE_NAME / "ext-cm-table")
    assert ann.source.kind == "mesh" and ann.source.path == "table_cm.obj" and len(ann.source.sha256) == 64
    assert abs(ann.height - 0.75) < 1e-6 and len(ann.walls) == 1
    model = F.furniture_model(ann, root / F.STAGE_NAME / "ext-cm-table")
    assert model.mesh_vertices is not None and abs(model.mesh_vertices[:, 2].max() - 0.75) < 1e-6


@pytest.mark.skipif(not DEV.is_dir(), reason="dev furniture (../shared/data/furniture) not present")
@pytest.mark.parametrize("rel,wall", [("sideboard/sideboard.sdf", "back"), ("table_1m/table_1m.sdf", None),
                                      ("kitchen_table/kitchen_table.sdf", None), ("reemc_table/table.sdf", None)])
def test_dev_furniture_annotates(rel, wall):
    manifest = FurnitureManifest(id=rel.split("/")[0], path=rel, walls=(WallDecl(side=wall),) if wall else ())
    ann, vertices, _ = F.build_external(manifest, DEV / rel, CFG)
    top = float(vertices[:, 2].max())
    assert any(abs(w.height - top) < 0.01 for w in ann.workspaces), ([w.height for w in ann.workspaces], top)
    assert len(ann.camera_cells) > 0 and len(ann.look_to_cells) > 0 and ann.lv > 0
