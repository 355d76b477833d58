"""COLLADA and Gazebo SDF furniture read as their tools mean them.

- COLLADA in centimetres, Z-up and Y-up, reads back in metres with z up; a manifest's
  unit_factor / up_axis override the file only when given.
- A self-made Gazebo model tree (tmp dir) exercises model:// with a model path (config
  and GAZEBO_MODEL_PATH), file://, relative URIs, <pose> on model/link/collision/visual,
  <scale>, box/cylinder/sphere primitives, several links and <include>; workspaces come
  from the collision geometry, the visual geometry is written for rendering.
- Every AWS bookstore model that has its meshes and every gazebo model in ../shared is
  annotated, or rejected for a reason a person would agree with (skipped without it).
"""

from __future__ import annotations

import re
import textwrap
from pathlib import Path

import numpy as np
import pytest
import trimesh
import yaml

from homegrasp.pipeline.io.furniture import read_annotation
from homegrasp.pipeline.io.meshes import collada_asset, read_mesh, read_obj
from homegrasp.pipeline.stage import UnitRejected
from homegrasp.pipeline.store import open_store
from homegrasp.schemas.config import load_config
from homegrasp.schemas.furniture import FurnitureManifest
from homegrasp.stages.furniture import furniture_annotation as F

from stage_runs import run_stages_for_test

CFG = load_config("tiny").furniture
SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "furniture"


def _table_m() -> trimesh.Trimesh:
    """A 1.0 x 0.6 m table, top at 0.75 m, with ONE off-centre leg: up/down and axis swaps show."""
    top = trimesh.creation.box((1.0, 0.6, 0.03), trimesh.transformations.translation_matrix((0, 0, 0.735)))
    leg = trimesh.creation.box((0.08, 0.08, 0.72), trimesh.transformations.translation_matrix((0.4, 0.2, 0.36)))
    return trimesh.util.concatenate([top, leg])


def write_dae(path: Path, mesh_zup_m: trimesh.Trimesh, unit_m: float, up: str) -> None:
    """Write ``mesh_zup_m`` (metres, z up) as COLLADA in units of ``unit_m`` metres with ``<up_axis>`` ``up``."""
    v = np.asarray(mesh_zup_m.vertices) / unit_m
    if up == "Y_UP":  # the file's +y is up: (x, y, z)_zup is written as (x, z, -y)
        v = np.stack([v[:, 0], v[:, 2], -v[:, 1]], axis=1)
    text = trimesh.exchange.dae.export_collada(trimesh.Trimesh(v, mesh_zup_m.faces, process=False))
    text = text.decode() if isinstance(text, bytes) else text
    text = re.sub(r"<up_axis>\w+</up_axis>", f'<unit name="u" meter="{unit_m}"/><up_axis>{up}</up_axis>', text)
    Path(path).write_text(text)


@pytest.mark.parametrize("up", ["Z_UP", "Y_UP"])
def test_collada_in_centimetres_reads_in_metres_z_up(tmp_path, up):
    path = tmp_path / f"table_{up}.dae"
    write_dae(path, _table_m(), 0.01, up)
    assert collada_asset(path) == (0.01, up[0].lower())
    mesh, units = read_mesh(path)
    assert units.unit_factor == 0.01 and units.unit_from == "file" and units.up_axis == up[0].lower()
    np.testing.assert_allclose(mesh.bounds, _table_m().bounds, atol=1e-6)
    # the furniture stage: top workspace at 0.75 m, the leg where it was (not mirrored, not swapped)
    ann, v, _ = F.build_external(FurnitureManifest(id="t", path=path.name), path, CFG)
    assert [round(w.height, 4) for w in ann.workspaces] == [0.75]
    assert ann.source.unit_factor == 0.01 and ann.source.up_axis == up[0].lower()
    leg = v[v[:, 2] < 0.5]
    np.testing.assert_allclose(leg[:, :2].mean(axis=0), [0.4, 0.2], atol=1e-6)
    # given fields override the file: read as metres, it is 100x too tall and rejected
    with pytest.raises(UnitRejected, match="75.00 m tall"):
        F.build_external(FurnitureManifest(id="t", path=path.name, unit_factor=1.0, up_axis="z" if up == "Z_UP" else "y"),
                         path, CFG)


# ---------------------------------------------------------------- a self-made Gazebo model tree


def _sdf(body: str, version: str = "1.6") -> str:
    return f'<?xml version="1.0"?>\n<sdf version="{version}">\n{textwrap.indent(textwrap.dedent(body), "  ")}</sdf>\n'


def _model_tree(base: Path) -> Path:
    """world_pkg/models/desk/model.sdf (the unit) + gz_models/lamp (a model found only via the model path).

    desk (model pose: raised by 1.0 m, cancelled by centring on the floor):
      link top (pose z 0.7): collision box 1.2 x 0.6 x 0.04 at z +0.02  -> top face 0.74 m
                             visual mesh model://desk/meshes/top.dae (cm) with <scale> 2 1 1
      link legs: collision mesh file://models/desk/meshes/leg.stl (pose x -0.5) and a relative
                 meshes/leg.stl (pose x 0.5, y 0.2), each 0.05 x 0.05 x 0.72 m
      link shelf (pose z 0.2, yaw 90 deg): collision cylinder r 0.1 l 0.04 at (0.3, 0, 0) -> a disc
                 centred at (0, 0.3) on z 0.22; a sphere r 0.03 as visual only
      include model://lamp at (-0.4, -0.1, 0.74): lamp = box 0.1 x 0.1 x 0.02 base (top 0.76 m)
    """
    pkg = base / "world_pkg"
    desk = pkg / "models" / "desk"
    (desk / "meshes").mkdir(parents=True)
    leg = trimesh.creation.box((0.05, 0.05, 0.72), trimesh.transformations.translation_matrix((0, 0, 0.36)))
    leg.export(desk / "meshes" / "leg.stl")
    write_dae(desk / "meshes" / "top.dae", trimesh.creation.box((0.6, 0.6, 0.04)), 0.01, "Z_UP")
    (desk / "model.config").write_text("<model><name>desk</name><sdf version='1.6'>model.sdf</sdf></model>\n")
    (desk / "model.sdf").write_text(_sdf("""\
        <model name="desk">
          <static>true</static>
          <pose>0 0 1.0 0 0 0</pose>
          <link name="top">
            <pose>0 0 0.7 0 0 0</pose>
            <collision name="board"><pose>0 0 0.02 0 0 0</pose>
              <geometry><box><size>1.2 0.6 0.04</size></box></geometry></collision>
            <visual name="board"><pose>0 0 0.02 0 0 0</pose>
              <geometry><mesh><uri>model://desk/meshes/top.dae</uri><scale>2 1 1</scale></mesh></geometry></visual>
          </link>
          <link name="legs">
            <collision name="left"><pose>-0.5 0 0 0 0 0</pose>
              <geometry><mesh><uri>file://models/desk/meshes/leg.stl</uri></mesh></geometry></collision>
            <collision name="right"><pose>0.5 0.2 0 0 0 0</pose>
              <geometry><mesh><uri>meshes/leg.stl</uri></mesh></geometry></collision>
          </link>
          <link name="shelf">
            <pose>0 0 0.2 0 0 1.5707963267948966</pose>
            <collision name="disc"><pose>0.3 0 0 0 0 0</pose>
              <geometry><cylinder><radius>0.1</radius><length>0.04</length></cylinder></geometry></collision>
            <visual name="knob"><geometry><sphere><radius>0.03</radius></sphere></geometry></visual>
          </link>
          <include><uri>model://lamp</uri><pose>-0.4 -0.1 0.74 0 0 0</pose></include>
        </model>
        """))
    lamp = base / "gz_models" / "lamp"
    lamp.mkdir(parents=True)
    (lamp / "model.config").write_text("<model><name>lamp</name><sdf version='1.4'>old.sdf</sdf>"
                                       "<sdf version='1.6'>lamp.sdf</sdf></model>\n")
    (lamp / "old.sdf").write_text(_sdf("<model name='lamp'><link name='l'/></model>\n", "1.4"))
    (lamp / "lamp.sdf").write_text(_sdf("""\
        <model name="lamp">
          <pose>5 5 5 0 0 0</pose>
          <link name="base"><collision name="c"><pose>0 0 0.01 0 0 0</pose>
            <geometry><box><size>0.1 0.1 0.02</size></box></geometry></collision></link>
        </model>
        """))
    return desk / "model.sdf"


def test_self_made_sdf_read_as_gazebo_reads_it(tmp_path, monkeypatch):
    for var in ("GAZEBO_MODEL_PATH", "GZ_SIM_RESOURCE_PATH", "IGN_GAZEBO_RESOURCE_PATH", "GAZEBO_RESOURCE_PATH"):
        monkeypatch.delenv(var, raising=False)
    sdf = _model_tree(tmp_path)
    manifest_dir = tmp_path / "manifests"
    manifest_dir.mkdir()
    entry = FurnitureManifest(id="desk", path="../world_pkg/models/desk/model.sdf")
    (manifest_dir / "units.yaml").write_text(yaml.safe_dump({"units": [entry.model_dump(mode="json")]}))

    # the included model is nowhere on the path: a clear rejection naming the URI
    with pytest.raises(UnitRejected, match="included model not found: model://lamp"):
        F.build_external(entry, sdf, CFG, manifest_dir)

    cfg = CFG.model_copy(update={"model_path": (str(tmp_path / "gz_models"),)})
    ann, v, f, vis_v, vis_f = F.build_external_geometry(entry, sdf, cfg, manifest_dir)
    heights = sorted(round(w.height, 4) for w in ann.workspaces)
    assert heights == [0.22, 0.74, 0.76], heights
    # collision extents: x from the board (1.2 m), y from the board (-0.3) to the disc (+0.4),
    # z from the floor (legs) to the lamp top; centring shifts y by -0.05 m
    np.testing.assert_allclose(np.ptp(v, axis=0), [1.2, 0.7, 0.76], atol=1e-6)
    disc = next(w for w in ann.workspaces if abs(w.height - 0.22) < 1e-6)
    centre = np.asarray(disc.polygon).mean(axis=0)  # yaw 90 deg moved the disc from +x to +y
    np.testing.assert_allclose(centre, [0.0, 0.25], atol=0.01)
    assert abs(disc.area - np.pi * 0.1**2) < 0.002
    lamp = next(w for w in ann.workspaces if abs(w.height - 0.76) < 1e-6)
    np.testing.assert_allclose(np.asarray(lamp.polygon).mean(axis=0), [-0.4, -0.15], atol=0.01)
    # visual: the COLLADA board in cm scaled 2 x 1 x 1 (1.2 x 0.6 x 0.04 m) plus the sphere; no legs
    np.testing.assert_allclose(np.ptp(vis_v[vis_v[:, 2] > 0.5], axis=0), [1.2, 0.6, 0.04], atol=1e-6)
    assert vis_v[:, 2].min() > 0.15 and len(vis_f) != len(f)
    notes = " ".join(ann.source.notes)
    assert "model://desk/meshes/top.dae: unit 0.01 m (file), up z (file), scale 2 1 1" in notes
    assert "links 4" in notes and "collision_cylinder 1" in notes and "visual_sphere 1" in notes
    assert "included model://lamp" in notes and "includes 1" in notes

    # the same through the engine, with the model path from the environment instead of the config
    monkeypatch.setenv("GAZEBO_MODEL_PATH", str(tmp_path / "nowhere") + ":" + str(tmp_path / "gz_models"))
    config = load_config("tiny", overrides={"furniture": {"n_tables": 0, "n_shelves": 0,
                                                          "manifests": [str(manifest_dir / "units.yaml")]}})
    root = tmp_path / "root"
    run_stages_for_test(root, config, stages=[F.STAGE_NAME])
    unit = open_store(root).unit_dir(F.STAGE_NAME, "ext-desk")
    ann2 = read_annotation(unit)
    assert ann2.workspaces == ann.workspaces and ann2.files.collision_mesh == "collision.obj"
    cv, _ = read_obj(unit / "collision.obj")
    vv, _ = read_obj(unit / "visual.obj")
    np.testing.assert_allclose(cv, v, atol=1e-6)
    np.testing.assert_allclose(vv, vis_v, atol=1e-6)
    model = F.furniture_model(ann2, unit)
    assert model.mesh_vertices is not None and len(model.mesh_vertices) == len(cv)  # fcl/pybullet collide with collision
    urdf = (unit / "furniture.urdf").read_text()
    assert 'filename="visual.obj"' in urdf and 'filename="collision.obj"' in urdf


def test_uri_forms(tmp_path):
    from homegrasp.pipeline.io.furniture import model_search_path, resolve_uri

    sdf_dir = tmp_path / "pkg" / "models" / "m"
    (sdf_dir / "meshes").mkdir(parents=True)
    target = sdf_dir / "meshes" / "x.stl"
    target.write_text("solid x\nendsolid x\n")
    other = tmp_path / "lib" / "n" / "meshes"
    other.mkdir(parents=True)
    (other / "y.stl").write_text("solid y\nendsolid y\n")
    search = model_search_path((str(tmp_path / "lib"),), None, environ={})
    assert resolve_uri("model://m/meshes/x.stl", sdf_dir, search) == target
    assert resolve_uri("model:///m/meshes/x.stl", sdf_dir, search) == target  # gazebo's table_marble writes this
    assert resolve_uri("file://models/m/meshes/x.stl", sdf_dir, search) == target
    assert resolve_uri("meshes/x.stl", sdf_dir, search) == target
    assert resolve_uri(f"file://{target}", sdf_dir, search) == target
    assert resolve_uri(str(target), sdf_dir, search) == target
    assert resolve_uri("model://n/meshes/y.stl", sdf_dir, search) == other / "y.stl"
    with pytest.raises(FileNotFoundError, match="mesh not found: model://q/z.dae"):
        resolve_uri("model://q/z.dae", sdf_dir, search)
    env = {"GAZEBO_MODEL_PATH": "/a:/b", "GZ_SIM_RESOURCE_PATH": "/c"}
    got = model_search_path(("/cfg",), tmp_path / "man", environ=env)
    assert [str(p) for p in got[:4]] == ["/cfg", "/a", "/b", "/c"] and got[4] == (tmp_path / "man").resolve()


# ---------------------------------------------------------------- the real models in ../shared

AWS = sorted((SHARED / "aws_bookstore" / "models").glob("*/model.sdf")) if SHARED.is_dir() else []
GAZEBO = sorted((SHARED / "gazebo_models").glob("*/model.sdf")) if SHARED.is_dir() else []
# (top workspace height m, unit footprint extent m) measured from the files: the cm/inch units
# and table_marble's <scale> 0.25 applied (read as metres they would be 100x / 39x / 4x larger)
EXPECTED = {
    "aws_robomaker_retail_BookshelfA_01": (2.12, 1.48), "aws_robomaker_retail_BookshelfB_01": (2.16, 2.67),
    "aws_robomaker_retail_BookshelfC_01": (0.76, 0.87), "aws_robomaker_retail_ChairB_01": (0.75, 0.45),
    "aws_robomaker_retail_DeskA_01": (1.02, 3.62), "aws_robomaker_retail_Holder_01": (0.01, 0.19),
    "aws_robomaker_retail_InfoDesk_01": (1.07, 3.21),
    "bookshelf": (1.20, 0.92), "cabinet": (1.02, 0.49), "cafe_table": (0.78, 0.91), "table": (1.01, 1.50),
    "table_marble": (0.96, 2.61),
}
REJECTED = {"aws_robomaker_retail_DeskB_01": "unit footprint is 5.99 m across, above max_footprint_m 5.0"}


@pytest.mark.skipif(not SHARED.is_dir(), reason="dev furniture (../shared/data/furniture) not present")
@pytest.mark.parametrize("sdf", AWS + GAZEBO, ids=lambda p: p.parent.name)
def test_shared_gazebo_and_aws_models(sdf):
    name = sdf.parent.name
    meshes = re.findall(r"<uri>\s*((?:model|file)://[^<]*\.(?:dae|DAE|stl|obj))\s*</uri>", sdf.read_text())
    manifest = FurnitureManifest(id=name, path=sdf.name, category="shelf" if "shelf" in name.lower() else "table")
    cfg = load_config("default").furniture
    if name in REJECTED:
        with pytest.raises(UnitRejected, match=REJECTED[name]):
            F.build_external(manifest, sdf, cfg)
        return
    ann, v, f, vis_v, vis_f = F.build_external_geometry(manifest, sdf, cfg)
    top, footprint = EXPECTED[name]
    assert abs(max(w.height for w in ann.workspaces) - top) < 0.01, [w.height for w in ann.workspaces]
    assert abs(float(np.ptp(v[:, :2], axis=0).max()) - footprint) < 0.01
    assert ann.camera_cells and ann.look_to_cells and ann.lv > 0
    notes = " ".join(ann.source.notes)
    if name.startswith("aws_"):
        assert meshes and "unit 0.01 m (file)" in notes
        if name.endswith("BookshelfA_01"):  # its visual mesh is absent upstream: the collision geometry renders
            assert "visual 'visual' skipped: mesh not found" in notes and "the collision geometry renders" in notes
        else:
            assert len(vis_f) != len(f)  # a separate visual mesh
    if name == "table_marble":
        assert "model:///table_marble/meshes/table_lightmap.dae: unit 1 m (file), up z (file), scale 0.25 0.25 0.25" in notes
    if name == "cafe_table":  # boxes collide, the inch COLLADA renders
        assert "collision_box 3" in notes and "unit 0.0254 m (file)" in notes
        assert abs(float(vis_v[:, 2].max()) - 0.775) < 0.01


def test_world_file_picks_a_model(tmp_path):
    """A Gazebo world: the manifest names one of its models (an <include> or an inline <model>);
    ``model://`` finds the package's ``models/`` folder as a ROS package exports it."""
    sdf = _model_tree(tmp_path)
    worlds = tmp_path / "world_pkg" / "worlds"
    worlds.mkdir()
    (worlds / "shop.world").write_text(_sdf("""\
        <world name="shop">
          <include><uri>model://ground_plane</uri></include>
          <include><uri>model://sun</uri></include>
          <include><name>my_desk</name><uri>model://desk</uri><pose>3 4 0 0 0 0.7</pose></include>
          <model name="crate"><static>true</static><pose>-2 0 0 0 0 0</pose>
            <link name="l"><collision name="c"><pose>0 0 0.2 0 0 0</pose>
              <geometry><box><size>0.5 0.4 0.4</size></box></geometry></collision></link></model>
        </world>
        """))
    cfg = CFG.model_copy(update={"model_path": (str(tmp_path / "gz_models"),)})
    world = worlds / "shop.world"
    with pytest.raises(UnitRejected, match=r"SDF world with 2 models: name one.*'my_desk', 'crate'"):
        F.build_external(FurnitureManifest(id="w", path="shop.world"), world, cfg)
    with pytest.raises(UnitRejected, match="no model 'sofa' in the world"):
        F.build_external(FurnitureManifest(id="w", path="shop.world", model="sofa"), world, cfg)
    desk_alone = F.build_external(FurnitureManifest(id="d", path="model.sdf"), sdf, cfg)[0]
    ann = F.build_external(FurnitureManifest(id="w", path="shop.world", model="my_desk"), world, cfg)[0]
    assert ann.workspaces == desk_alone.workspaces  # its own frame: the world pose (incl. yaw 0.7) is dropped
    assert "world shop.world: model 'my_desk'" in " ".join(ann.source.notes)
    crate = F.build_external(FurnitureManifest(id="c", path="shop.world", model="crate"), world, cfg)[0]
    assert [round(w.height, 4) for w in crate.workspaces] == [0.4] and abs(crate.workspaces[0].area - 0.2) < 1e-6
