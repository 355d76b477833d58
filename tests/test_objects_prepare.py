"""objects.prepare + objects.grasps end to end through the real engine: built-in sets, the
CoACD cache, the URDF in pybullet, file round trips, determinism, and the OCRTOC dev meshes."""

from pathlib import Path

import numpy as np
import pybullet as pb
import pytest
import trimesh

from homegrasp.object_sets import BUILTIN_SETS, resolve_set
from homegrasp.pipeline.io.objects import read_grasps, read_hulls, read_object
from homegrasp.pipeline.store import digest_dir, open_store
from homegrasp.schemas.config import load_config

from stage_runs import run_stages_for_test

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
STAGES = ["objects.prepare", "objects.grasps"]


def _cfg(sets, n=3, grasps=20, **objects):
    return load_config("tiny", overrides={"objects": {"sets": list(sets), "max_per_set": n, **objects},
                                          "grasps": {"target_count": grasps, "max_attempts": 300}})


# The pybullet_data household sets: their duck and teddy go through the CoACD hull refinement
# (15-60 CPU-s), so they run in `make test`, not in the fast tier.
REFINED_SETS = ("pybullet-household", "tabletop-household")


@pytest.mark.parametrize("set_name", [pytest.param(s, marks=pytest.mark.slow) if s in REFINED_SETS else s
                                      for s in BUILTIN_SETS])
def test_builtin_set_prepares_end_to_end(set_name, tmp_path):
    # tabletop-household's duck and teddy at their drawn widths keep their shipped pieces: the
    # CoACD refinement (a CPU-minute on them) has tests of its own (test_objects_hull_bound)
    cfg = _cfg([set_name], **({"coacd_refine": []} if set_name == "tabletop-household" else {}))
    run_stages_for_test(tmp_path / "ds", cfg, stages=STAGES)
    store = open_store(tmp_path / "ds")
    keys = [e.id for e in resolve_set(set_name, 3)]
    assert store.committed_keys("objects.prepare") == sorted(keys)
    assert store.committed_keys("objects.grasps") == sorted(keys)
    for key in keys:
        unit = store.unit_dir("objects.prepare", key)
        rec = read_object(unit)
        hulls = read_hulls(unit)
        assert rec.n_hulls == len(hulls) >= 1
        # random_width sets (GP-net tabletop) scale the smallest extent to 6-10 cm: long shapes grow
        assert 0.005 < max(rec.extents_m) < (0.5 if set_name.startswith("tabletop-") else 0.3)
        assert abs(sum(p.probability for p in rec.stable_poses) - 1.0) < 1e-9
        g = read_grasps(store.unit_dir("objects.grasps", key))
        assert len(g) > 0 and (g.width <= cfg.gripper.max_opening_m).all()
        assert np.allclose(g.T_obj_tcp[:, :3, 3], g.contacts.mean(axis=1))


def test_urdf_loads_in_pybullet_with_com_at_origin_and_friction(tmp_path):
    cfg = _cfg(["procedural-household"], n=5)
    run_stages_for_test(tmp_path / "ds", cfg, stages=["objects.prepare"])
    unit = open_store(tmp_path / "ds").unit_dir("objects.prepare", "procedural-household--004-mug")
    rec = read_object(unit)
    mesh = trimesh.load(unit / "visual.obj", force="mesh", process=False)
    assert np.allclose(trimesh.Trimesh(mesh.vertices, mesh.faces).center_mass, 0.0, atol=1e-6)
    inertia = np.array(rec.inertia)
    assert np.allclose(inertia, inertia.T) and not np.allclose(inertia, np.eye(3)) and (np.linalg.eigvalsh(inertia) > 0).all()
    cid = pb.connect(pb.DIRECT)
    try:
        body = pb.loadURDF(str(unit / "object.urdf"), physicsClientId=cid)
        info = pb.getDynamicsInfo(body, -1, physicsClientId=cid)
        assert abs(info[0] - rec.mass_kg) < 1e-9
        assert np.allclose(info[3], 0.0, atol=1e-9)  # inertial frame = link frame = COM
        assert abs(info[1] - 1.0) < 1e-9 and abs(info[6] - 0.001) < 1e-9 and abs(info[7] - 0.001) < 1e-9
        shapes = pb.getCollisionShapeData(body, -1, physicsClientId=cid)
        assert len(shapes) >= 1
    finally:
        pb.disconnect(cid)


def _l_shape_manifest(tmp_path: Path) -> Path:
    root = tmp_path / "lset"
    root.mkdir()
    a = trimesh.creation.box((0.08, 0.02, 0.02))
    b = trimesh.creation.box((0.02, 0.06, 0.02))
    b.apply_translation((-0.03, 0.02, 0.0))
    trimesh.boolean.union([a, b], engine="manifold").export(root / "ell.stl")
    (root / "set.yaml").write_text("name: lset\nsource: {kind: files, files: [ell.stl]}\n")
    return root / "set.yaml"


def _decompose_after(barrier, mesh_file: str, cache: str) -> tuple[dict, list]:
    from homegrasp.schemas.config.objects import COACD_PROFILES
    from homegrasp.stages.objects.convex_decomposition import decompose

    mesh = trimesh.load(mesh_file, force="mesh")
    counts: dict = {}
    barrier.wait()  # both processes ask for the same entry at the same moment
    hulls = decompose(mesh, COACD_PROFILES["fast"], Path(cache), lambda k, v: counts.__setitem__(k, v))
    return counts, hulls


def test_two_processes_wanting_one_decomposition_run_coacd_once(tmp_path, monkeypatch):
    """Two processes of one host on one cache, the same L-shape at the same moment: one runs
    CoACD, the other waits on the entry's lock and reads its file."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    mesh_file = _l_shape_manifest(tmp_path).with_name("ell.stl")
    # spawn, as the engine's pool: a fork of this (threaded) test process can deadlock in CoACD
    ctx = mp.get_context("spawn")
    barrier = ctx.Manager().Barrier(2)
    with ProcessPoolExecutor(2, mp_context=ctx) as pool:
        runs = [f.result() for f in [pool.submit(_decompose_after, barrier, str(mesh_file), str(tmp_path / "c"))
                                     for _ in range(2)]]
    assert sorted(c.get("coacd_decompositions", 0) for c, _ in runs) == [0, 1], runs
    assert sorted(c.get("coacd_cache_hits", 0) for c, _ in runs) == [0, 1], runs
    (_, a), (_, b) = runs
    assert len(a) >= 2 and len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))


def test_coacd_cache_second_run_decomposes_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    cfg = _cfg([str(_l_shape_manifest(tmp_path))])
    cache = tmp_path / "cache"
    first = run_stages_for_test(tmp_path / "a", cfg, stages=["objects.prepare"], cache_dir=cache)
    second = run_stages_for_test(tmp_path / "b", cfg, stages=["objects.prepare"], cache_dir=cache)
    c1, c2 = first.stages[0].counters, second.stages[0].counters
    assert c1.get("coacd_decompositions") == 1
    assert c2.get("coacd_decompositions", 0) == 0 and c2.get("coacd_cache_hits") == 1
    ua = open_store(tmp_path / "a").unit_dir("objects.prepare", "lset--ell")
    ub = open_store(tmp_path / "b").unit_dir("objects.prepare", "lset--ell")
    assert read_object(ua).decomposition == "coacd" and read_object(ua).n_hulls >= 2
    assert digest_dir(ua) == digest_dir(ub)


def test_outputs_byte_identical_for_same_seed(tmp_path):
    cfg = _cfg(["blocks"], n=2)
    for name in ("a", "b"):
        run_stages_for_test(tmp_path / name, cfg, stages=STAGES)
    for stage in STAGES:
        for key in open_store(tmp_path / "a").committed_keys(stage):
            assert digest_dir(open_store(tmp_path / "a").unit_dir(stage, key)) == digest_dir(open_store(tmp_path / "b").unit_dir(stage, key))


@pytest.mark.slow
@pytest.mark.skipif(not (DATA / "objects" / "ocrtoc").is_dir(), reason="shared dev meshes not present")
def test_ocrtoc_meshes_prepare(tmp_path):
    manifest = tmp_path / "ocrtoc.yaml"
    manifest.write_text(f"name: ocrtoc\nroot: {DATA / 'objects' / 'ocrtoc'}\n"
                        "source: {kind: dir, glob: '*/model.urdf', name_from: parent}\n")
    names = [e.name for e in resolve_set(str(manifest))][:3]
    cfg = _cfg([str(manifest)], n=3, coacd_refine=[])  # the shipped pieces, measured but not refined
    run_stages_for_test(tmp_path / "ds", cfg, stages=STAGES)
    store = open_store(tmp_path / "ds")
    assert store.committed_keys("objects.prepare") == sorted(f"ocrtoc--{n}" for n in names)
    for key in store.committed_keys("objects.prepare"):
        rec = read_object(store.unit_dir("objects.prepare", key))
        assert rec.decomposition == "source_pieces"
        d = rec.hull_deviation  # within the bound, or the note says by how much it is not
        assert (d.p99_m <= 0.002 and d.max_m <= 0.004) or any(n.startswith("hull deviation: p99") for n in rec.notes)
    assert len(store.committed_keys("objects.grasps")) == 3
