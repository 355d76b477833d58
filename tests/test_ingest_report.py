"""Ingestion report and object preview on a real root: every input listed with its outcome
(prepared / repaired (what) / rejected (why)), on the terminal and as CSV / JSON."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import trimesh
import yaml
from mesh_inputs import write_meshes
from PIL import Image
from typer.testing import CliRunner

from homegrasp.cli.app import app
from homegrasp.pipeline.io.meshes import write_obj
from homegrasp.pipeline.io.report import furniture_report, object_report
from homegrasp.registry import REGISTRY
from homegrasp.schemas.config import load_config
from homegrasp.schemas.furniture import FurnitureManifest
from homegrasp.stages.objects.object_figures import PREVIEW_SIZE_PX, gripper_segments, pick_grasps

from stage_runs import run_stages_for_test


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    base = tmp_path_factory.mktemp("ingest")
    box = trimesh.creation.box((0.05, 0.03, 0.07))
    b2 = trimesh.creation.box((0.04, 0.03, 0.07), trimesh.transformations.translation_matrix((0.045, 0.03, 0.0)))
    pair = trimesh.util.concatenate([box, b2])  # share the edge x = 0.025, y = 0.015
    pair.merge_vertices()
    objs = write_meshes(base / "objs", {"good": box, "pair": pair, "mm": trimesh.creation.box((70.0, 40.0, 30.0))})
    (objs / "set.yaml").write_text("name: mine\nsource: {kind: dir, glob: '*.obj', name_from: stem}\n")
    table = trimesh.util.concatenate([
        trimesh.creation.box((1.0, 0.6, 0.03), trimesh.transformations.translation_matrix((0, 0, 0.735))),
        trimesh.creation.box((0.1, 0.1, 0.72), trimesh.transformations.translation_matrix((0.3, 0.1, 0.36)))])
    write_obj(base / "table_cm.obj", [(np.asarray(table.vertices) * 100, table.faces)])
    units = [FurnitureManifest(id="cm-table", path="table_cm.obj", unit_factor=0.01),
             FurnitureManifest(id="missing", path="nope.sdf")]
    (base / "furniture.yaml").write_text(yaml.safe_dump({"units": [u.model_dump(mode="json") for u in units]}))
    cfg = load_config("tiny", overrides={"objects": {"sets": [str(objs / "set.yaml")], "max_per_set": None},
                                         "grasps": {"target_count": 10, "max_attempts": 300},
                                         "furniture": {"n_tables": 1, "n_shelves": 0,
                                                       "manifests": [str(base / "furniture.yaml")]}})
    root = base / "root"
    run_stages_for_test(root, cfg, stages=["objects.prepare", "objects.grasps", "furniture.annotate"])
    return root


def test_object_report_rows(root):
    rows = {r["id"]: r for r in object_report(root, REGISTRY)}
    assert set(rows) == {"mine--good", "mine--pair", "mine--mm"}
    assert rows["mine--good"]["outcome"] == "prepared" and rows["mine--good"]["detail"] == ""
    assert rows["mine--good"]["extents_mm"] == "50.0 x 30.0 x 70.0" and rows["mine--good"]["n_hulls"] == 1
    assert isinstance(rows["mine--good"]["grasps"], int) and rows["mine--good"]["grasps"] > 0
    assert rows["mine--good"]["hull_p99_mm"] == rows["mine--good"]["hull_max_mm"] == 0.0  # a box under its own hull
    assert rows["mine--good"]["hull_above_2mm"] == 0.0
    assert rows["mine--pair"]["outcome"] == "repaired"
    assert rows["mine--pair"]["detail"].startswith("repaired: non-manifold (1 edges shared by more than two faces)")
    assert abs(rows["mine--pair"]["volume_cm3"] - (105.0 + 84.0)) < 1.0
    assert rows["mine--mm"]["outcome"] == "rejected" and rows["mine--mm"]["detail"].startswith("too large: 70")
    assert rows["mine--mm"]["grasps"] == ""


def test_furniture_report_rows(root):
    rows = {r["id"]: r for r in furniture_report(root, REGISTRY)}
    assert set(rows) == {"table-000", "ext-cm-table", "ext-missing"}
    t = rows["ext-cm-table"]
    assert t["outcome"] == "prepared" and t["units"] == "unit 0.01 m, up z" and "(manifest)" in t["detail"]
    assert t["extents_m"] == "1.00 x 0.60 x 0.75" and t["n_workspaces"] == 1 and t["workspace_heights_m"] == "0.75"
    assert rows["ext-missing"]["outcome"] == "rejected" and "furniture mesh not found: nope.sdf" in rows["ext-missing"]["detail"]
    assert rows["table-000"]["outcome"] == "prepared" and rows["table-000"]["units"] == "procedural"


def test_report_commands_write_table_csv_json(root, tmp_path):
    res = CliRunner().invoke(app, ["objects", "report", str(root), "-o", str(tmp_path / "objects.csv")])
    assert res.exit_code == 0, res.output
    assert "3 inputs: 1 prepared, 1 rejected, 1 repaired" in res.output
    assert "mine--mm" in res.output and "too large" in res.output
    with open(tmp_path / "objects.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["outcome"] for r in rows] == ["prepared", "rejected", "repaired"]
    res = CliRunner().invoke(app, ["furniture", "report", str(root), "-o", str(tmp_path / "furniture.json")])
    assert res.exit_code == 0, res.output
    data = json.loads((tmp_path / "furniture.json").read_text())
    assert {r["id"]: r["outcome"] for r in data} == {"ext-cm-table": "prepared", "ext-missing": "rejected",
                                                    "table-000": "prepared"}
    assert "3 inputs: 2 prepared, 1 rejected" in res.output


def test_objects_preview(root, tmp_path):
    out = tmp_path / "pair.png"
    res = CliRunner().invoke(app, ["objects", "preview", "mine--pair", "--root", str(root), "-o", str(out), "--grasps", "3"])
    assert res.exit_code == 0, res.output
    assert "3 grasps" in res.output and "hulls" in res.output
    with Image.open(out) as im:
        assert im.size == PREVIEW_SIZE_PX
        px = np.asarray(im.convert("RGB"), dtype=np.int32)
    red = (px[..., 0] > 180) & (px[..., 1] < 90) & (px[..., 2] < 90)  # the crimson grippers are drawn
    assert red.sum() > 100
    bad = CliRunner().invoke(app, ["objects", "preview", "mine--mm", "--root", str(root), "-o", str(tmp_path / "x.png")])
    assert bad.exit_code != 0 and "no prepared object 'mine--mm'" in bad.output


def test_gripper_drawing_geometry():
    from homegrasp.schemas.gripper import GRIPPER_PRESETS

    g = GRIPPER_PRESETS["pal"]
    T = np.eye(4)
    T[:3, 3] = (0.1, 0.0, 0.0)
    segs = gripper_segments(g, T, 0.04)
    assert segs.shape == (36, 2, 3)
    pads = segs[12:].reshape(-1, 3)
    # pads' inner faces 0.04 m apart about the TCP along x; the palm sits tcp_offset behind it along -z
    assert abs(np.sort(np.unique(np.round(pads[:, 0] - 0.1, 6)))[1] + 0.02) < 1e-9
    assert abs(segs[:12].reshape(-1, 3)[:, 2].max() + g.tcp_offset_m) < 1e-9
    assert list(pick_grasps(np.array([0.1, 0.9, 0.5, 0.7]), 2)) == [1, 0]
