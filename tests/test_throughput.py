"""The throughput shortcuts of ``scenes.simulate`` give exactly what the plain path gives.

- A rendered pixel window equals the same pixels of the full image (TinyRenderer), on
  asymmetric meshes (pybullet duck and mug) on a table, and ``boxes_pixel_window`` holds
  every object pixel of the full image.
- ``sample_views`` with the object boxes (frustum culling + window pre-check) keeps the
  same views, in the same order, with the same rejection count, as without them.
- Testing only the grasps visible in some view (``contacts_visible_in_views``) leaves every
  image's projected grasp records unchanged, while it runs fewer physics trials; so does
  projecting the records with the filter's kept steps 1-3 (``ContactsSeen``).
- The bodies a target's trials keep dynamic, found with one batched fcl query over all
  its orientations, are the union of what each pose alone finds (duck and mug).
- ``bench/throughput.py`` summarises done-record counters into the figures it reports.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet_data
import pytest
from test_scenes_stage import cube_grasps

from bench.throughput import cost_summary
from homegrasp.pipeline.seeding import unit_rng
from homegrasp.pipeline.stage import UnitContext
from homegrasp.schemas.config import load_config
from homegrasp.schemas.config.grasp_test import GraspTestConfig
from homegrasp.schemas.conventions import look_at
from homegrasp.schemas.gripper import GRIPPER_PRESETS
from homegrasp.schemas.outcomes import SEG_FIRST_OBJECT, SEG_FLOOR, SEG_FURNITURE
from homegrasp.schemas.records import DoneRecord
from homegrasp.stages.scenes import scene_simulation
from homegrasp.stages.scenes.contact_projection import ContactsSeen, visible_contacts, visible_grasps
from homegrasp.stages.scenes.grasp_prefilter import closing_volume_owners
from homegrasp.stages.scenes.grasp_testing import GraspTester
from homegrasp.stages.scenes.rendering import boxes_pixel_window, intrinsics, render, sample_views
from homegrasp.stages.scenes.scene_drop import DropWorld, drop_objects
from homegrasp.stages.scenes.scene_simulation import (
    NAME,
    SplitInputs,
    contacts_seen_filter,
    contacts_visible_in_views,
    object_box_corners,
)
from homegrasp.stages.sim.physics import PhysicsWorld
from homegrasp.stages.sim.scene_model import PlacedObject, SettledScene

import scenes_fixtures as F

DATA = Path(pybullet_data.getDataPath())
ASYMMETRIC = ("duck_vhacd.urdf", "objects/mug.urdf")


def _asymmetric_scene(tmp: Path, world: PhysicsWorld) -> tuple[dict[int, int], SettledScene]:
    """Floor, the box table and the duck and mug on it (not settled: poses as placed)."""
    furniture = F.table(tmp)
    seg = {world.load_floor(): SEG_FLOOR, world.load_urdf(furniture.urdf_path, fixed=True): SEG_FURNITURE}
    objects = []
    for k, (name, xy, yaw) in enumerate(zip(ASYMMETRIC, ((-0.12, 0.05), (0.15, -0.08)), (0.7, 2.1))):
        T = np.eye(4)
        T[:3, :3] = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
        T[:3, 3] = (*xy, F.TABLE_SIZE[2] + 0.05)
        body = world.load_urdf(DATA / name, T)
        seg[body] = SEG_FIRST_OBJECT + k
        # The hull box: pybullet's own collision vertices of the body (world frame).
        verts = world.collision_vertices(body)
        T_inv = np.linalg.inv(world.pose(body))
        hull = verts @ T_inv[:3, :3].T + T_inv[:3, 3]
        objects.append(PlacedObject(instance=k, object_id=name, urdf_path=DATA / name, scale=1.0,
                                    T_world_obj=world.pose(body), hulls=(hull,)))
    return seg, SettledScene(scene_id="asym", furniture=furniture, objects=tuple(objects))


@pytest.fixture(scope="module")
def asym(tmp_path_factory):
    world = PhysicsWorld()
    seg, scene = _asymmetric_scene(tmp_path_factory.mktemp("asym"), world)
    yield world, seg, scene
    world.close()


def test_window_render_matches_the_full_image(asym):
    world, seg_of, scene = asym
    cfg = load_config("default").scenes.render  # 640 x 480
    K = intrinsics(cfg)
    rng = np.random.default_rng(3)
    corners = object_box_corners(scene)
    checked = 0
    for _ in range(4):
        origin = np.array([rng.uniform(-0.6, 0.6), rng.uniform(-1.2, -0.7), rng.uniform(1.0, 1.5)])
        T = look_at(origin, np.array([rng.uniform(-0.1, 0.1), 0.0, 0.75]))
        depth, seg = render(world, T, cfg, seg_of)
        roi = boxes_pixel_window(corners, T, K, cfg.width, cfg.height)
        assert roi is not None
        u0, v0, u1, v1 = roi
        d_w, s_w = render(world, T, cfg, seg_of, roi)
        assert s_w.shape == (v1 - v0, u1 - u0)
        assert np.array_equal(s_w, seg[v0:v1, u0:u1])
        assert np.abs(d_w - depth[v0:v1, u0:u1]).max() < 1e-4
        # Every object pixel of the full image is inside the window, and both objects show.
        assert int((s_w >= SEG_FIRST_OBJECT).sum()) == int((seg >= SEG_FIRST_OBJECT).sum()) > 0
        assert set(np.unique(s_w[s_w >= SEG_FIRST_OBJECT])) == {SEG_FIRST_OBJECT, SEG_FIRST_OBJECT + 1}
        checked += 1
    assert checked == 4


def test_window_precheck_keeps_the_same_views(asym):
    world, seg_of, scene = asym
    cfg = load_config("tiny").scenes.render.model_copy(update={"max_rejections": 50})
    corners = object_box_corners(scene)
    # Low cameras see the solid table hide the objects (boxes in the frustum, no object pixel:
    # the window pre-check), wide look-to points miss them (frustum culling).
    def origin(r):
        low, high = r.uniform(0.2, 0.6), r.uniform(1.1, 1.5)
        return np.array([r.uniform(-0.5, 0.5), r.uniform(-1.6, -1.0), low if r.random() < 0.5 else high])

    def look(r):
        wide = np.array([r.uniform(-3.0, 3.0), r.uniform(-0.3, 1.0), r.uniform(0.0, 0.75)])
        return wide if r.random() < 0.5 else np.array([0.0, 0.0, 0.75])

    plain, rej_plain = sample_views(world, 8, cfg, seg_of, origin, look, np.random.default_rng(5))
    stats: dict[str, int] = {}
    fast, rej_fast = sample_views(world, 8, cfg, seg_of, origin, look, np.random.default_rng(5), corners, stats)
    assert rej_plain == rej_fast
    # Both shortcuts were taken, and only kept viewpoints were rendered in full.
    assert stats["culled"] >= 1 and stats["window_rejected"] >= 1
    assert stats["culled"] + stats["window_rejected"] == rej_fast and stats["full_renders"] == 8
    assert len(plain) == len(fast) == 8
    for a, b in zip(plain, fast):
        assert np.array_equal(a.T_world_cam, b.T_world_cam)
        assert np.array_equal(a.depth, b.depth) and np.array_equal(a.segmentation, b.segmentation)


def _records_and_images(tmp: Path, use_filter: bool, reuse: bool = False):
    config = load_config("tiny")
    cfg = config.scenes
    rng, entropy = unit_rng(config.run.seed, NAME, "train-00000")
    out = tmp / f"out{int(use_filter)}{int(reuse)}"
    out.mkdir(parents=True, exist_ok=True)
    ctx = UnitContext(config=config, stage=NAME, key="train-00000", rng=rng, seed_entropy=entropy, out_dir=out,
                      inputs=None, cache_dir=tmp / "cache")
    cubes = [F.cube_object(tmp, "cube5", 0.05), F.cube_object(tmp, "cube6", 0.06)]
    inputs = SplitInputs(objects=cubes, object_dirs={}, furniture=[])
    inputs._grasps.update({"cube5": cube_grasps("cube5", 0.05, 5), "cube6": cube_grasps("cube6", 0.06, 5)})
    top = F.TableTop()
    r = ctx.child_rng(1)
    with DropWorld(F.table(tmp), cfg.drop) as dw:
        drop = drop_objects(dw, "s", F.table(tmp), 4.0, inputs.objects, top.sample_position, top.contains, cfg.drop, r)
        scene = drop.scene
        assert len(scene.objects) >= 2
        # One camera sees the table from the front: the far sides of the cubes are hidden.
        views, _ = sample_views(dw.world, 2, cfg.render, dw.segment_of_body(drop.bodies),
                                lambda g: np.array([g.uniform(-0.1, 0.1), -1.0, 1.2]),
                                lambda g: np.array([0.0, 0.0, 0.72]), r)
        K = intrinsics(cfg.render)
        body_of = np.array([drop.bodies[i] for i in range(len(scene.objects))], dtype=np.int64)
        seen = ContactsSeen(views, K, body_of, dw.world, cfg.projection)
        flt = (contacts_seen_filter(seen) if reuse else contacts_visible_in_views(views, K, body_of, dw.world,
                                                                                  cfg.projection)) \
            if use_filter else None
        records = scene_simulation.tested_grasp_records(ctx, scene, inputs, r, [], None, flt)
        per_image = []
        for j, v in enumerate(views):
            kept = seen.of_records(records, j) if reuse else None
            if kept is not None:  # what the filter kept is what the records' own steps 1-3 give
                idx, uv, pc = visible_contacts(records.contacts, records.instance, v.T_world_cam, K, v.depth, body_of,
                                               dw.world, cfg.projection)
                assert np.array_equal(kept[0], idx) and len(idx) > 0
                assert np.array_equal(kept[1][idx], uv[idx]) and np.array_equal(kept[2][idx], pc[idx])
            per_image.append(visible_grasps(records, v.T_world_cam, K, v.depth, v.depth, body_of, dw.world,
                                            cfg.projection, kept))
    return ctx.counters, len(records), per_image


def test_testing_only_visible_grasps_keeps_every_image_label(tmp_path):
    """... and so does projecting the records with the filter's own steps 1-3 (``ContactsSeen``,
    what the stage does) instead of a second pass over the records."""
    c_all, n_all, images_all = _records_and_images(tmp_path, False)
    c_vis, n_vis, images_vis = _records_and_images(tmp_path, True)
    c_re, n_re, images_re = _records_and_images(tmp_path, True, reuse=True)
    assert c_vis["grasp_test.skipped_invisible_grasps"] > 0
    assert n_vis < n_all and n_re == n_vis
    assert c_vis["grasp_test.physics_trials"] < c_all["grasp_test.physics_trials"]
    assert sum(len(g["uv"]) for g in images_all) > 0
    for a, b, c in zip(images_all, images_vis, images_re):
        assert a.keys() == b.keys() == c.keys()
        for k in a:
            assert np.array_equal(a[k], b[k]) and np.array_equal(a[k], c[k]), k


def test_dynamic_bodies_of_a_batch_are_the_union_over_its_poses(asym):
    _, _, scene = asym
    rng = np.random.default_rng(5)
    n = 80
    centres = np.array([o.T_world_obj[:3, 3] for o in scene.objects])
    T = np.repeat(np.eye(4)[None], n, axis=0)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T  # random rotations from unit quaternions
    T[:, :3, :3] = np.stack([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                             [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                             [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]).transpose(2, 0, 1)
    T[:, :3, 3] = centres[rng.integers(len(centres), size=n)] + rng.normal(0.0, 0.03, size=(n, 3))
    with GraspTester(scene, GRIPPER_PRESETS["pal"], GraspTestConfig()) as tester:
        per_pose = [closing_volume_owners(tester.models, T[i:i + 1], tester.obstacles)[0] for i in range(n)]
        assert closing_volume_owners(tester.models, T, tester.obstacles) == per_pose
        assert {0} in per_pose and {1} in per_pose and set() in per_pose  # the poses reach either object or none
        for instance in (0, 1):
            union = set().union(*(tester._dynamic_set(instance, T[i:i + 1]) for i in range(n)))
            assert tester._dynamic_set(instance, T) == union == {0, 1}


def test_cost_summary_reports_the_counters():
    counters = {"images": 10.0, "scenes": 1.0, "cpu_s.total": 5.0, "cpu_s.physics": 2.0, "cpu_s.render": 1.0,
                "grasp_test.physics_trials": 100.0, "grasp_test.prefiltered": 300.0, "grasp_test.too_wide": 100.0,
                "grasp_test.worlds_built": 2.0, "worker.peak_rss_mb": 400.0}
    recs = {"train-00000": DoneRecord(stage=NAME, key="train-00000", fingerprint="f", digest="d", seed_entropy=[1],
                                      counters=counters, pid=7)}
    s = cost_summary({"records": recs, "digest": "x", "wall_s": 1.0, "load_before": [0], "load_after": [0]})
    assert s["cpu_s_per_image"] == 0.5
    assert s["physics_trial_mean_ms"] == 20.0
    assert s["orientations_per_cpu_s"] == 100.0 and s["tested_orientations_per_cpu_s"] == 80.0
    assert s["projected_core_hours_542055_images"] == round(0.5 * 542055 / 3600, 1)
    assert s["peak_rss_mb_per_worker"] == {"7": 400.0} and s["worlds_built"] == 2
    assert s["unit_digests"] == {"train-00000": "d"}   # per unit: the before/after byte comparison
    assert s["cpu_s_per_image_by_step"]["other"] == pytest.approx(0.2)
