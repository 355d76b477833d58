"""Collision hulls bounded by the visual surface (issue 20): pybullet's mug is open to a pad,
an open single-sided cup is made a solid wall, and the bound is enforced or noted."""

from pathlib import Path

import numpy as np
import pytest
import trimesh

from homegrasp.object_sets import ObjectEntry, resolve_set
from homegrasp.pipeline.stage import UnitRejected
from homegrasp.schemas.config import load_config
from homegrasp.schemas.conventions import make_transform, rotation_about_x
from homegrasp.stages.objects.object_preparation import prepare_object
from homegrasp.stages.sim.gripper_collision import box_gripper, obstacle_from_hulls, poses_collide

CFG = load_config("tiny")
DOWN = rotation_about_x(np.pi)  # approach (TCP z) pointing down, closing axis x


def _entry(set_yaml: Path, name: str) -> ObjectEntry:
    return next(e for e in resolve_set(str(set_yaml)) if e.name == name)


def _rim_poses(T_src: np.ndarray, com_source) -> np.ndarray:
    """Poses given in the source mesh frame, moved into the object frame (origin = COM)."""
    T = np.array(T_src, dtype=np.float64)
    T[..., :3, 3] -= np.asarray(com_source)
    return T


@pytest.fixture(scope="module")
def pybullet_mug(tmp_path_factory):
    base = tmp_path_factory.mktemp("mug")
    (base / "set.yaml").write_text("name: pb\nsource: {kind: pybullet_data, files: {mug: objects/mug.urdf}}\n")
    rec, files = prepare_object(_entry(base / "set.yaml", "mug"), CFG, base / "cache")
    return rec, files


@pytest.mark.slow
def test_pybullet_mug_hulls_meet_the_bound_and_leave_the_cup_open(pybullet_mug):
    """Rim grasp on pybullet's mug (cup: inner radius 32.6 mm, outer 41 mm, cavity from
    z = 8.6 mm to the rim at 100 mm, handle along +y): TCP over the wall at z = 90 mm,
    approach down, open 80 mm, so one pad (x in [-13, -3] mm) hangs inside the cup. The
    shipped V-HACD pieces fill the cup (p99 ~20 mm); the prepared hulls must not. The ladder:
    ``fast`` skipped (the pieces stand out by more than 5x the bound), ``fine`` (p99 2.85 mm)
    tightened to 1.75 mm -- one CoACD run (~43 CPU-s) where fast, fine and finer took ~130."""
    rec, files = pybullet_mug
    d = rec.hull_deviation
    assert d.p99_m <= CFG.objects.hull_p99_bound_m and d.max_m <= CFG.objects.hull_max_bound_m, d
    assert rec.decomposition == "coacd" and any(n.startswith("hulls refined: source_pieces") for n in rec.notes)
    # the V-HACD pieces (p99 ~20 mm) are far out: fast is skipped; fine's hulls cut back to the solid meet the bound
    assert any("; 1 CoACD decomposition(s) tried" in n for n in rec.notes), rec.notes
    assert any(n.startswith("hulls tightened") for n in rec.notes), rec.notes
    g = box_gripper(CFG.gripper)
    rim = _rim_poses(make_transform(DOWN, [0.0368, 0.0, 0.09])[None], rec.com_source)
    hulls = obstacle_from_hulls(files["hulls"])
    assert poses_collide(g, rim, 0.08, hulls).tolist() == [False]  # the pad inside the cup meets nothing
    # the same pose against the cup as one hull (the geometry the camera does not see) collides
    solid_cup = obstacle_from_hulls([np.concatenate(files["hulls"])])
    assert poses_collide(g, rim, 0.08, solid_cup).tolist() == [True]
    # closed to 6 mm the pads sit inside the 8.4 mm wall: the wall is there
    assert poses_collide(g, rim, 0.006, hulls).tolist() == [True]


def _open_cup(radius=0.035, height=0.09, sections=24) -> trimesh.Trimesh:
    """A cylinder without its lid: single faces, open at the top."""
    c = trimesh.creation.cylinder(radius, height, sections=sections,
                                  transform=trimesh.transformations.translation_matrix((0, 0, height / 2)))
    cup = trimesh.Trimesh(c.vertices, c.faces[c.face_normals[:, 2] < 0.9])
    cup.remove_unreferenced_vertices()
    return cup


@pytest.mark.slow
def test_open_single_sided_cup_prepares_as_a_wall(tmp_path):
    cup = _open_cup()
    assert not cup.is_watertight
    cup.export(tmp_path / "cup.obj")
    (tmp_path / "set.yaml").write_text("name: mine\nsource: {kind: files, files: [cup.obj]}\nmass: {rule: density, density: 1000}\n")
    rec, files = prepare_object(_entry(tmp_path / "set.yaml", "cup"), CFG, tmp_path / "cache")
    wall = [n for n in rec.notes if n.startswith("repaired: open surface")]
    assert wall and "3 mm thick" in wall[0], rec.notes
    # the wall's volume: about area x thickness (thinner where vertex normals bend at the bottom edge)
    t = CFG.objects.surface_wall_thickness_m
    assert 0.75 * cup.area * t < rec.volume_m3 < 1.05 * cup.area * t, (rec.volume_m3, cup.area * t)
    assert rec.mass_kg == pytest.approx(1000 * rec.volume_m3)  # the mass follows the wall volume
    # the rendered mesh is the open cup as given
    v, f = files["visual"]
    assert len(f) == len(cup.faces) and not trimesh.Trimesh(v, f, process=False).is_watertight
    d = rec.hull_deviation
    assert d.p99_m <= CFG.objects.hull_p99_bound_m and d.max_m <= CFG.objects.hull_max_bound_m, d
    # a rim grasp: one pad inside the cup is free, closed onto the wall it collides
    g = box_gripper(CFG.gripper)
    rim = _rim_poses(make_transform(DOWN, [0.035, 0.0, 0.08])[None], rec.com_source)
    hulls = obstacle_from_hulls(files["hulls"])
    assert poses_collide(g, rim, 0.08, hulls).tolist() == [False]
    assert poses_collide(g, rim, 0.002, hulls).tolist() == [True]


def test_hull_deviation_above_the_limit_is_rejected_or_noted(tmp_path):
    """An L-shaped block whose only hull (the source gives one convex piece) fills the notch
    by up to 20 mm: with no CoACD refinement it keeps a note, or is rejected by the limit."""
    a, h = 0.04, 0.02
    box_a = trimesh.creation.box((2 * a, a, h), trimesh.transformations.translation_matrix((a, a / 2, h / 2)))
    box_b = trimesh.creation.box((a, 2 * a, h), trimesh.transformations.translation_matrix((a / 2, a, h / 2)))
    ell = trimesh.boolean.union([box_a, box_b], engine="manifold")
    ell.export(tmp_path / "ell.obj")
    (tmp_path / "set.yaml").write_text("name: mine\nsource: {kind: files, files: [ell.obj]}\n")
    entry = _entry(tmp_path / "set.yaml", "ell")
    # convex_volume_ratio 0.8: the L (7/8 of its hull) counts as convex -> one hull, then no refinement
    noted = load_config("tiny", overrides={"objects": {"convex_volume_ratio": 0.8, "coacd_refine": []}})
    rec, _ = prepare_object(entry, noted, tmp_path / "cache")
    assert rec.decomposition == "single_hull"
    assert rec.hull_deviation.max_m == pytest.approx(a / 2, rel=0.05)
    assert any(n.startswith("hull deviation: p99") for n in rec.notes), rec.notes
    strict = load_config("tiny", overrides={"objects": {"convex_volume_ratio": 0.8, "coacd_refine": [],
                                                        "max_hull_deviation_m": 0.004}})
    with pytest.raises(UnitRejected, match="hull deviation: p99"):
        prepare_object(entry, strict, tmp_path / "cache")
