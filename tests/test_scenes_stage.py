"""The scenes.simulate pipeline on a real (small) scene: drop, render + noise, grasp test,
projection, shard write and read-back; and the stage through the engine on the tiny preset."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from homegrasp.pipeline.io.objects import GraspTable
from homegrasp.pipeline.io.shards import (
    open_shard,
    read_all_grasps,
    read_grasp_offsets,
    read_grasps_of_image,
    read_image,
    read_shard_attrs,
    write_shard,
)
from homegrasp.pipeline.seeding import unit_rng
from homegrasp.pipeline.stage import UnitContext
from homegrasp.registry import REGISTRY
from homegrasp.schemas.config import load_config
from homegrasp.schemas.objects import GraspSummary
from homegrasp.schemas.outcomes import SEG_FIRST_OBJECT, Outcome
from homegrasp.schemas.shard import ShardAttrs
from homegrasp.stages.scenes.scene_simulation import (
    NAME,
    SceneSite,
    SplitInputs,
    build_scene,
    list_units,
    scenes_of_unit,
    shard_arrays,
)

import scenes_fixtures as F


def cube_grasps(object_id: str, edge: float, n_offsets: int = 3) -> GraspTable:
    """Antipodal grasps across opposite side faces of a cube (x and y closing axes), top-down at omega = 0."""
    rows = []
    for axis in (np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])):
        side = np.cross([0.0, 0.0, 1.0], axis)
        for k in np.linspace(-0.25, 0.25, n_offsets) * edge:
            centre = side * k
            z = np.array([0.0, 0.0, -1.0])
            T = np.eye(4)
            T[:3, :3] = np.stack([axis, np.cross(z, axis), z], axis=1)
            T[:3, 3] = centre
            rows.append((np.stack([centre - axis * edge / 2, centre + axis * edge / 2]), T))
    n = len(rows)
    summary = GraspSummary(object_id=object_id, n_grasps=n, n_attempts=n, n_eps_evaluations=0, difficulty=None,
                           fc_threshold=0.5, gripper="pal", max_opening_m=0.08, approach_rule="test")
    return GraspTable(object_id=object_id, contacts=np.stack([r[0] for r in rows]), width=np.full(n, edge),
                      eps_fc=np.full(n, 1.0), T_obj_tcp=np.stack([r[1] for r in rows]),
                      collision_free=np.full(n, 4095, dtype=np.uint16), summary=summary)


def _context(tmp_path, config, key="train-00000") -> UnitContext:
    rng, entropy = unit_rng(config.run.seed, NAME, key)
    out = tmp_path / "out"
    out.mkdir(exist_ok=True)
    return UnitContext(config=config, stage=NAME, key=key, rng=rng, seed_entropy=entropy, out_dir=out, inputs=None,
                       cache_dir=tmp_path / "cache")


def _site(tmp_path) -> SceneSite:
    top = F.TableTop()
    return SceneSite(furniture_id="test-table", model=F.table(tmp_path), lambda_o=3.0, lambda_i=2.0,
                     sample_position=top.sample_position, contains=top.contains,
                     sample_origin=lambda r: np.array([r.uniform(-0.3, 0.3), -1.0, r.uniform(1.1, 1.4)]),
                     sample_look_to=lambda r: np.array([r.uniform(-0.2, 0.2), r.uniform(-0.1, 0.1), 0.72]))


def _inputs(tmp_path) -> SplitInputs:
    cubes = [F.cube_object(tmp_path, "cube5", 0.05), F.cube_object(tmp_path, "cube10", 0.10)]
    inputs = SplitInputs(objects=cubes, object_dirs={}, furniture=[])
    inputs._grasps.update({"cube5": cube_grasps("cube5", 0.05), "cube10": cube_grasps("cube10", 0.10)})
    return inputs


def _scene(tmp_path, config):
    ctx = _context(tmp_path, config)
    # Scene generator 1 places both cube sizes (checked below, so a change of draws is noticed).
    out = build_scene(ctx, "train-000000", "train", [1, 2], _site(tmp_path), _inputs(tmp_path), ctx.child_rng(1))
    return ctx, out


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("scene")
    config = load_config("tiny")
    ctx, out = _scene(tmp, config)
    cfg = config.scenes.render
    from homegrasp.stages.scenes.rendering import intrinsics

    arrays = shard_arrays([out], intrinsics(cfg), cfg.height, cfg.width)
    attrs = ShardAttrs(schema_version="1", unit_key=ctx.key, scenes=[out.record], image_width=cfg.width,
                       image_height=cfg.height)
    write_shard(ctx.out_dir, arrays, attrs, config.store)
    return tmp, config, ctx, out, arrays


def test_scene_is_labelled_and_projected(built):
    _, config, ctx, out, arrays = built
    n_inst = len(out.record.object_ids)
    assert n_inst >= 1 and len(out.depth_clean) >= config.scenes.render.min_images
    seg = arrays["images/segmentation"]
    assert seg.max() < SEG_FIRST_OBJECT + n_inst
    g = {k.split("/")[1]: v for k, v in arrays.items() if k.startswith("grasps/")}
    assert len(g["uv"]) > 0, "some contacts must be visible"
    # Every stored contact pixel shows its own object in the segmentation (visibility was
    # decided by the clean depth and the ray test).
    offsets = arrays["images/grasp_offsets"]
    img = np.repeat(np.arange(len(offsets) - 1), np.diff(offsets))
    shown = seg[img, g["uv"][:, 1], g["uv"][:, 0]]
    assert np.mean(shown == SEG_FIRST_OBJECT + g["instance"]) > 0.95
    # Labels: the 5 cm cube is graspable from the top, the 10 cm cube is too wide.
    ids = np.array(out.record.object_ids)[g["instance"]]
    assert (ids == "cube5").any() and (ids == "cube10").any()
    assert g["success"][ids == "cube5"].any()
    assert not g["success"][ids == "cube10"].any()
    assert np.all(g["outcomes"][ids == "cube10"] == Outcome.TOO_WIDE)
    # A success's stored orientation succeeded; a failure's did not.
    stored = g["outcomes"][np.arange(len(g["uv"])), g["orientation_index"]]
    assert np.array_equal(stored == Outcome.SUCCESS, g["success"])
    assert np.allclose(np.linalg.norm(g["quat_cam"], axis=1), 1.0, atol=1e-5) and np.all(g["quat_cam"][:, 0] >= 0)
    for step in ("drop", "render", "noise", "projection", "physics"):
        assert f"cpu_s.{step}" in ctx.counters


def test_shard_reads_back(built):
    tmp, config, ctx, out, arrays = built
    shard = open_shard(ctx.out_dir)
    attrs = read_shard_attrs(shard)
    assert attrs.scenes[0].object_ids == out.record.object_ids
    offsets = read_grasp_offsets(shard)
    assert np.array_equal(offsets, arrays["images/grasp_offsets"])
    last = len(offsets) - 2
    image = read_image(shard, last)
    assert np.array_equal(image["depth_noisy"], arrays["images/depth_noisy"][last])
    assert np.array_equal(image["segmentation"], arrays["images/segmentation"][last])
    assert image["scene"]["scene_id"] == "train-000000"
    grasps = read_grasps_of_image(shard, last, offsets)
    a, b = offsets[last], offsets[last + 1]
    for name, col in grasps.items():
        assert np.array_equal(col, arrays[f"grasps/{name}"][a:b])
    assert len(read_all_grasps(shard)["uv"]) == offsets[-1]


def test_scene_is_deterministic(built, tmp_path):
    _, config, _, out, _ = built
    _, again = _scene(tmp_path, config)
    assert again.record == out.record
    for a, b in zip(out.depth_noisy, again.depth_noisy):
        assert np.array_equal(a, b)
    for ga, gb in zip(out.grasps, again.grasps):
        for k in ga:
            assert np.array_equal(ga[k], gb[k])


def test_unit_keys():
    config = load_config("tiny", overrides={"run": {"split": "all"}, "scenes": {"scenes_per_shard": 2}})
    keys = list_units(config)
    assert keys == ["train-00000", "val-00000", "test-00000"]
    assert scenes_of_unit(config, "train-00000") == ("train", [0, 1])


@pytest.mark.skipif(importlib.util.find_spec("homegrasp.stages.objects.grasp_sampling") is None,
                    reason="objects.grasps stage not available yet")
@pytest.mark.slow
def test_tiny_preset_through_the_engine(tiny_upstream_copy):
    """The scene stage on the tiny upstream (objects, grasps, furniture committed by the engine)."""
    from stage_runs import run_stages_for_test

    config = load_config("tiny")
    root = tiny_upstream_copy
    report = run_stages_for_test(root, config, stages=["objects.prepare", "objects.grasps", "furniture.annotate", NAME])
    assert report.failed == 0
    keys = list_units(config)
    done = [k for k in keys if (root / NAME / k / "zarr.json").is_file()]
    assert done, "no scenes.simulate unit committed"
    shard = open_shard(root / NAME / done[0])
    attrs = read_shard_attrs(shard)
    assert attrs.unit_key == done[0] and attrs.image_height == config.scenes.render.height
    assert shard["images/depth_noisy"].shape[1:] == (config.scenes.render.height, config.scenes.render.width)
    from homegrasp.pipeline.check import check_path

    result = check_path(root, REGISTRY)
    assert result.violations == [] and result.units > 0


def test_check_unit_finds_violations(built, tmp_path):
    _, config, ctx, out, arrays = built
    from homegrasp.pipeline.check import check_path

    assert check_path(ctx.out_dir, REGISTRY).violations == []
    bad = dict(arrays)
    seg = arrays["images/segmentation"].copy()
    seg[0, 0, 0] = SEG_FIRST_OBJECT + len(out.record.object_ids)
    bad["images/segmentation"] = seg
    flags = arrays["grasps/success"].copy()
    flags[0] = not flags[0]
    bad["grasps/success"] = flags
    cfg = config.scenes.render
    attrs = ShardAttrs(schema_version="1", unit_key=ctx.key, scenes=[out.record], image_width=cfg.width,
                       image_height=cfg.height)
    write_shard(tmp_path / "bad", bad, attrs, config.store)
    violations = check_path(tmp_path / "bad", REGISTRY).violations
    found = [(Path(v.path).relative_to(tmp_path / "bad").as_posix(), v.index) for v in violations]
    # Each fault once (layout and shard invariants are checked in one place each).
    assert sorted(found) == [("grasps/success", (0,)), ("images/segmentation", (0,))], violations


def test_edge_cases_are_recorded(tmp_path):
    from dataclasses import replace

    config = load_config("tiny")
    ctx = _context(tmp_path, config)
    site = _site(tmp_path)
    off = replace(site, sample_position=lambda r: (0, np.array([0.6, r.uniform(-0.1, 0.1), 0.7])))
    out = build_scene(ctx, "train-000000", "train", [1], off, _inputs(tmp_path), np.random.default_rng(0))
    assert not out.depth_clean and out.record.notes[-1] == "failed: every dropped object was removed"
    assert out.record.removals and all(r.reason == "left_workspace" for r in out.record.removals)
    # Cameras looking away from the table: views are kept after 25 rejections, with a note.
    away = replace(site, sample_origin=lambda r: np.array([0.0, -1.0, 1.2]),
                   sample_look_to=lambda r: np.array([r.uniform(-0.5, 0.5), -3.0, 1.5]))
    out = build_scene(ctx, "train-000000", "train", [1], away, _inputs(tmp_path), np.random.default_rng(0))
    assert len(out.depth_clean) == config.scenes.render.min_images
    assert "no view sees an object" in out.record.notes
    assert out.record.n_images_rejected == config.scenes.render.min_images * config.scenes.render.max_rejections
    assert all(len(g["uv"]) == 0 for g in out.grasps)


def test_furniture_pybullet_refuses_rejects_the_unit(tmp_path):
    """Bad input: a furniture URDF pybullet cannot load is a UnitRejected with the reason."""
    from dataclasses import replace

    from homegrasp.pipeline.stage import UnitRejected

    config = load_config("tiny")
    ctx = _context(tmp_path, config)
    site = _site(tmp_path)
    broken = tmp_path / "broken_table.urdf"
    broken.write_text("<robot name='t'><link name='a'>")
    bad = replace(site, model=replace(site.model, urdf_path=broken))
    with pytest.raises(UnitRejected, match="furniture test-table does not load"):
        build_scene(ctx, "train-000000", "train", [1], bad, _inputs(tmp_path), np.random.default_rng(0))


@pytest.mark.parametrize("reference_mode", [False, True])
def test_an_error_inside_the_grasp_test_fails_the_unit(tmp_path, reference_mode):
    """A grasp table with degenerate (all-zero) rotations makes the real grasp tester raise;
    the scene stage lets it propagate (the engine then retries and records a failure)
    instead of committing a shard with a note and no labels."""
    from dataclasses import replace

    config = load_config("tiny", overrides={"scenes": {"grasp_test": {"reference_mode": reference_mode}}})
    ctx = _context(tmp_path, config)
    inputs = _inputs(tmp_path)
    for oid in ("cube5", "cube10"):
        table = inputs._grasps[oid]
        T = table.T_obj_tcp.copy()
        T[:, :3, :3] = 0.0
        inputs._grasps[oid] = replace(table, T_obj_tcp=T, width=np.full(len(table.width), 0.03))
    with pytest.raises(ValueError, match="rotation matrix"):
        build_scene(ctx, "train-000000", "train", [1, 2], _site(tmp_path), inputs, ctx.child_rng(1))
