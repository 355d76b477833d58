"""``homegrasp check --deep`` on real simulated scenes of asymmetric meshes.

A real ``scenes.simulate`` run through the engine (objects.prepare, objects.grasps,
furniture.annotate, scenes.simulate; tiny preset with 320×240 images) with the
pybullet duck, bunny and torus and a procedural mug -- and a second one with OCRTOC
meshes when ``../shared/data`` is present -- must pass the deep check. The check must
fail, naming path and index, on the poses the old wrapper stored (pybullet's
principal-axes inertial frame instead of the object frame).
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import zarr

from homegrasp.pipeline.check import check_path
from homegrasp.pipeline.store import open_store
from homegrasp.registry import REGISTRY
from homegrasp.schemas.config.check import DeepCheckConfig
from homegrasp.schemas.conventions import intrinsic_matrix
from homegrasp.stages.scenes.deep_check import check_deep
from homegrasp.stages.scenes.label_consistency import (
    deprojection_error,
    instance_agreement,
    nearer_of_two,
    rasterize_depth,
    record_contacts,
)

from asym_objects import prepare
from conftest import SHARED_DATA, hg

STAGES = ("objects.prepare", "objects.grasps", "furniture.annotate", "scenes.simulate")
RENDER = {"width": 320, "height": 240, "fx": 310.15, "fy": 310.35, "cx": 165.65, "cy": 117.6}
OCRTOC_NAMES = ["spoon", "plastic_apple", "cracker_box", "sugar_box", "soap", "gelatin_box"]  # cheap to decompose; the spoon needs `finest`


def _build(tmp, shared=None, ocrtoc_names=None, builtin=True, scenes=2, ocrtoc_visual=False, objects=None):
    root, config = prepare(tmp, shared, stages=STAGES, ocrtoc_names=ocrtoc_names, builtin=builtin,
                           ocrtoc_visual=ocrtoc_visual,
                           overrides={"scenes": {"scenes_per_split": {"train": scenes}, "render": RENDER},
                                      "objects": objects or {}})
    assert open_store(root).committed_keys("scenes.simulate"), "no scene shard committed"
    return root


@pytest.fixture(scope="module")
def asym_root(tmp_path_factory):
    return _build(tmp_path_factory.mktemp("deep"))


def _assert_passes(root, min_objects: int, sample: int = 50):
    assert check_path(root, REGISTRY).violations == []
    res = check_deep(root, DeepCheckConfig(sample_images=sample))
    assert res.violations == [], res.violations[:10]
    med = res.medians()
    seen = [oid for oid, row in med.items() if row["instances"] > 0]
    assert res.instances >= 8 and len(seen) >= min_objects, med
    assert res.grasps >= 100
    for oid in seen:
        assert med[oid]["coverage"] >= 0.98 and med[oid]["depth_share"] >= 0.98, (oid, med[oid])
    return res


@pytest.mark.slow
def test_simulated_asymmetric_scenes_pass_the_deep_check(asym_root):
    res = _assert_passes(asym_root, min_objects=3)
    assert len(set(res.medians()) & {"asym--duck", "asym--bunny", "asym--torus", "pmug--004-mug"}) >= 3


@pytest.mark.slow
def test_cli_deep_prints_per_object_medians(asym_root, tmp_path):
    out = hg(tmp_path, "check", str(asym_root), "--deep", "--sample", "8", "--seed", "3").stdout
    assert "0 violations" in out.splitlines()[-1]
    assert "deep check, per-object medians" in out and "coverage" in out
    assert any(line.strip().startswith("asym--") for line in out.splitlines())


@pytest.mark.slow
def test_deep_check_finds_inertial_frame_poses(asym_root, tmp_path):
    """Store the poses the old wrapper stored -- the principal-axes inertial frame, T_world_obj ·
    T_link_inertial -- and the deep check must report coverage, depth and contact violations."""
    from homegrasp.pipeline.io.objects import read_object
    from homegrasp.stages.sim.physics import PhysicsWorld

    root = tmp_path / "root"
    shutil.copytree(asym_root, root)
    store = open_store(root)
    rotation = {}
    with PhysicsWorld() as world:
        for key in store.committed_keys("objects.prepare"):
            unit = store.unit_dir("objects.prepare", key)
            body = world.load_object(unit / read_object(unit).files.urdf, np.eye(4), 1.0)
            rotation[key] = world.link_inertial(body)
    for key in store.committed_keys("scenes.simulate"):
        g = zarr.open_group(str(store.unit_dir("scenes.simulate", key)), mode="a")
        ids = [oid for s in g.attrs["scenes"] for oid in s["object_ids"]]
        poses = np.asarray(g["scenes/object_pose"][...])
        g["scenes/object_pose"][...] = np.stack([T @ rotation[oid] for T, oid in zip(poses, ids)])
    res = check_deep(root, DeepCheckConfig(sample_images=50))
    kinds = {v.path.rsplit("/", 2)[-2] + "/" + v.path.rsplit("/", 1)[-1] for v in res.violations}
    assert {"images/segmentation", "grasps/tcp_cam", "grasps/grasp_index"} <= kinds, kinds
    seg = [v for v in res.violations if v.path.endswith("images/segmentation")]
    assert all("scenes.simulate/train-" in v.path and isinstance(v.index, tuple) for v in seg)
    assert any("duck" in v.message for v in seg)
    assert res.medians()["asym--duck"]["coverage"] < 0.95
    proc = hg(tmp_path, "check", str(root), "--deep", "--sample", "50", "--no-stage-checks", check=False)
    assert proc.returncode == 1 and "VIOLATION" in proc.stdout and "images/segmentation[(" in proc.stdout


@pytest.mark.slow
def test_ocrtoc_scenes_pass_the_deep_check(tmp_path):
    """OCRTOC visual meshes decomposed by our CoACD with the default hull refinement (not
    their shipped pieces): the hulls meet the bound, and the scenes pass the deep check."""
    if not SHARED_DATA.is_dir():
        pytest.skip("../shared/data is not present")
    from homegrasp.pipeline.io.objects import read_object
    from homegrasp.schemas.config import load_config

    cfg = load_config("tiny").objects
    root = _build(tmp_path, SHARED_DATA, OCRTOC_NAMES, builtin=False, scenes=1, ocrtoc_visual=True,
                  objects={"coacd_refine": list(cfg.coacd_refine)})
    store = open_store(root)
    for key in store.committed_keys("objects.prepare"):
        rec = read_object(store.unit_dir("objects.prepare", key))
        assert rec.decomposition in ("coacd", "single_hull") and rec.source.endswith("textured.obj"), key
        d = rec.hull_deviation
        assert d.p99_m <= cfg.hull_p99_bound_m and d.max_m <= cfg.hull_max_bound_m, (key, d)
    res = _assert_passes(root, min_objects=3, sample=25)
    assert all(oid.startswith("ocrtoc--") for oid in res.medians())


# ---------------------------------------------------------------- the pure geometry
def test_rasteriser_depth_is_exact_on_planes():
    K = intrinsic_matrix(100.0, 100.0, 31.5, 23.5)
    # a square 0.2 m wide at z = 1 m facing the camera: pixels u, v with |u - cx| <= 10 ...
    sq = np.array([[-0.1, -0.1, 1.0], [0.1, -0.1, 1.0], [0.1, 0.1, 1.0], [-0.1, 0.1, 1.0]])
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    d = rasterize_depth(sq, faces, K, 64, 48)
    hit = np.isfinite(d)
    u = np.arange(64)[None].repeat(48, 0)
    v = np.arange(48)[:, None].repeat(64, 1)
    expected = (np.abs(u - 31.5) <= 10) & (np.abs(v - 23.5) <= 10)
    assert np.array_equal(hit, expected) and np.allclose(d[hit], 1.0)
    # tilted plane z = 1 + 0.5 x: perspective-correct depth at every covered pixel
    tilt = sq.copy()
    tilt[:, 2] = 1.0 + 0.5 * tilt[:, 0]
    d = rasterize_depth(tilt, faces, K, 64, 48)
    hit = np.isfinite(d)
    x_over_z = (u - 31.5) / 100.0
    assert hit.sum() > 300 and np.allclose(d[hit], (1.0 / (1.0 - 0.5 * x_over_z))[hit], atol=1e-9)
    # the nearer of two overlapping surfaces wins; near/far clip per pixel
    both = np.concatenate([sq, sq * [1, 1, 2]])
    d = rasterize_depth(both, np.concatenate([faces, faces + 4]), K, 64, 48)
    assert np.allclose(d[np.isfinite(d)], 1.0)
    assert not np.isfinite(rasterize_depth(sq, faces, K, 64, 48, far=0.9)).any()


def test_agreement_contacts_and_deprojection():
    own = np.full((4, 5), np.inf)
    own[1:3, 1:4] = 1.0
    is_inst = np.zeros((4, 5), bool)
    is_inst[1:3, 0:4] = True                                     # 8 pixels, 6 covered
    clean = np.where(is_inst, 1.003, 0.0).astype(np.float32)
    clean[1, 1] = 1.2
    a = instance_agreement(own, np.ones((4, 5), bool), is_inst, clean, 0.005)
    assert a.seg_pixels == 8 and a.coverage == pytest.approx(0.75)
    assert a.depth_pixels == 6 and a.depth_share == pytest.approx(5 / 6)
    # identity orientation: closing axis = camera x
    c = record_contacts(np.array([[0.0, 0.0, 1.0]]), np.array([[1.0, 0, 0, 0]]), np.array([0.04]))
    assert np.allclose(c[0], [[-0.02, 0, 1.0], [0.02, 0, 1.0]])
    # 90° about z (w = cos 45°, z = sin 45°): closing axis = camera y
    c = record_contacts(np.zeros((1, 3)), np.array([[np.sqrt(0.5), 0, 0, np.sqrt(0.5)]]), np.array([0.04]))
    assert np.allclose(c[0], [[0, -0.02, 0], [0, 0.02, 0]])
    p = nearer_of_two(np.array([[[0.0, 0, 1.0], [0.0, 0, 0.9]]]))
    K = intrinsic_matrix(10.0, 10.0, 2.0, 1.5)
    depth = np.full((4, 5), 0.9, dtype=np.float32)
    assert deprojection_error(np.array([[2, 2]]), p, depth, K)[0] == pytest.approx(0.045, abs=1e-6)
    depth[2, 2] = 0.0
    assert deprojection_error(np.array([[2, 2]]), p, depth, K)[0] == np.inf


def test_hull_signed_distance_of_a_union():
    from homegrasp.stages.scenes.label_consistency import hull_signed_distance

    cube = np.array([[x, y, z] for x in (0.0, 1.0) for y in (0.0, 1.0) for z in (0.0, 1.0)])
    other = cube + [0.5, 0.0, 0.0]                        # overlapping: union spans x in [0, 1.5]
    p = np.array([[0.5, 0.5, 0.5], [2.0, 0.5, 0.5], [2.0, 2.0, 0.5], [0.75, 0.5, 0.9]])
    sd = hull_signed_distance([cube, other], p)
    assert sd[0] == pytest.approx(-0.5) and sd[1] == pytest.approx(0.5)
    assert sd[2] == pytest.approx(np.hypot(0.5, 1.0)) and sd[3] == pytest.approx(-0.1)
