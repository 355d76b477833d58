"""Tabletop datasets (SPEC §9): flip rule, static labels, camera sphere, and tiny end-to-end
runs of both presets on real objects (a duck among them) checked by ``homegrasp check --deep``."""

from __future__ import annotations

import numpy as np
import pytest

from homegrasp.pipeline.check import check_path
from homegrasp.pipeline.io.export_gpnetplus import export_dataset
from homegrasp.pipeline.io.shards import open_shard, read_all_grasps, read_shard_attrs
from homegrasp.pipeline.stage import UnitRejected
from homegrasp.pipeline.store import open_store
from homegrasp.registry import REGISTRY
from homegrasp.schemas.config import load_config
from homegrasp.schemas.config.tabletop import CameraSphereConfig
from homegrasp.schemas.conventions import camera_inclination, rotation_about_x
from homegrasp.schemas.gripper import GRIPPER_PRESETS
from homegrasp.schemas.outcomes import Outcome
from homegrasp.stages.dataset.dataset_stats import compute_stats
from homegrasp.stages.scenes.deep_check import check_deep
from homegrasp.stages.sim.gripper_collision import box_gripper, obstacle_from_hulls, poses_collide
from homegrasp.stages.tabletop.tabletop_scenes import (
    SUPPORT_ID,
    camera_sphere_pose,
    flip_from_below,
    list_units,
    parse_unit_key,
    plane_obstacle,
    resting_pose,
    static_labels,
    swept_gripper,
    unit_slices,
)
from homegrasp.training.loader import MAX_CONTACT_ERROR_M, GraspDataset

from conftest import copy_root
from stage_runs import run_stages_for_test

SMALL = {"scenes": {"render": {"width": 160, "height": 120, "fx": 155.1, "fy": 155.2, "cx": 82.8, "cy": 58.8}}}


def _pose(z_axis: np.ndarray) -> np.ndarray:
    z = np.asarray(z_axis, dtype=float) / np.linalg.norm(z_axis)
    x = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = x - (x @ z) * z
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    return T


def test_flip_rule_turns_grasps_from_below_by_180_degrees_about_x():
    T = np.stack([_pose([0.3, 0.0, 0.9]), _pose([0.0, 0.5, -0.8]), _pose([1.0, 0.0, 0.0])])
    out, flipped = flip_from_below(T)
    assert flipped.tolist() == [True, False, False]           # beta > 90 deg only (z has +z component)
    np.testing.assert_allclose(out[0, :3, :3], T[0, :3, :3] @ rotation_about_x(np.array([np.pi]))[0])
    np.testing.assert_allclose(out[0, :3, 0], T[0, :3, 0])     # x (contacts) unchanged
    np.testing.assert_allclose(out[1:], T[1:])
    beta = np.degrees(np.arccos(np.clip(-out[:, 2, 2], -1, 1)))
    assert (beta <= 90.0 + 1e-9).all()


def test_static_labels_need_quality_and_a_free_gripper():
    collides = np.array([[False, True], [False, False], [True, True]])
    codes = static_labels(collides, np.array([True, False, True]))
    assert codes.tolist() == [[Outcome.SUCCESS, Outcome.POSE_COLLIDES],
                              [Outcome.FAILED_TO_GRASP, Outcome.FAILED_TO_GRASP],
                              [Outcome.POSE_COLLIDES, Outcome.POSE_COLLIDES]]


def test_camera_sphere_ranges_and_upright_view_of_the_origin():
    cfg = CameraSphereConfig()
    rng = np.random.default_rng(3)
    for _ in range(200):
        T, (d, theta, phi) = camera_sphere_pose(cfg, rng)
        assert 0.4 <= np.linalg.norm(T[:3, 3]) <= 1.1 and abs(np.linalg.norm(T[:3, 3]) - d) < 1e-9
        assert 0.0 <= np.degrees(phi) <= 70.0
        assert abs(camera_inclination(T[None])[0] - phi) < 1e-9
        np.testing.assert_allclose(T[:3, 2], -T[:3, 3] / d, atol=1e-9)   # principal ray through the origin
        assert abs(T[2, 0]) < 1e-9                                      # x parallel to the plane


def test_plane_and_swept_gripper_collisions():
    g = box_gripper(GRIPPER_PRESETS["pal"])
    cube = np.array([[x, y, z] for x in (-0.02, 0.02) for y in (-0.02, 0.02) for z in (0.0, 0.04)])
    top = _pose([0.0, 0.0, -1.0])
    top[:3, 3] = [0.0, 0.0, 0.02]                       # top grasp at the cube's centre
    side_low = _pose([1.0, 0.0, 0.0])
    side_low[:3, 3] = [-0.03, 0.0, 0.005]               # fingers 5 mm above the plane, 11 cm long: hit it
    plane = plane_obstacle()
    assert poses_collide(g, np.stack([top, side_low]), 0.08, plane).tolist() == [False, True]
    # a side pose beyond the cube (its palm at x = 0.2 - 0.12 m) is free, but a 0.3 m linear
    # approach along +x towards it runs through the cube
    front = _pose([1.0, 0.0, 0.0])
    front[:3, 3] = [0.2, 0.0, 0.02]
    cube_obs = obstacle_from_hulls([cube])
    swept = swept_gripper(g, 0.3)
    assert not poses_collide(g, front[None], 0.08, cube_obs)[0]
    assert poses_collide(swept, front[None], 0.08, cube_obs)[0]


def test_resting_pose_centres_the_object_over_the_origin():
    T = np.eye(4)
    T[:3, 3] = [0.2, -0.1, 0.03]
    R = resting_pose(T)
    assert R[:3, 3].tolist() == [0.0, 0.0, 0.03]


@pytest.mark.parametrize(("poses", "images", "per_unit"), [(25, 100, 100), (25, 20, 100), (3, 7, 3), (4, 3, 7),
                                                       (1, 1, 1), (2, 5, 5)])
def test_unit_slices_cover_every_pose_image_once_within_the_bound(poses, images, per_unit):
    cfg = load_config("vgdset", overrides={"tabletop": {"max_stable_poses": poses, "images_per_pose": images,
                                                        "images_per_unit": per_unit}})
    slices = unit_slices(cfg.tabletop)
    seen = [(k, i) for sl in slices for k in sl.slots for i in range(sl.first, sl.stop)]
    assert sorted(seen) == [(k, i) for k in range(poses) for i in range(images)]   # each exactly once
    assert all(len(sl.slots) * (sl.stop - sl.first) <= max(per_unit, 1) for sl in slices)
    if images <= per_unit:   # whole poses, as many as fit
        assert all(sl.first == 0 and sl.stop == images for sl in slices)
        assert len(slices) == -(-poses // (per_unit // images))
    keys = list_units(cfg)
    assert len(keys) == len(set(keys)) == len(slices) * len({k.partition("-")[2].rpartition("-p")[0] for k in keys})
    for key in keys:
        split, object_id, sl = parse_unit_key(cfg, key)
        assert key == f"{split}-{object_id}-{sl.suffix}"
    with pytest.raises(UnitRejected, match="is not <split>-<object id>-<slice>"):
        parse_unit_key(cfg, "train-duck")


def _images_by_scene(root, keys) -> dict[tuple[str, int], dict[str, np.ndarray]]:
    """Every image of the tabletop shards ``keys`` by (scene id, image number within its pose), with its grasps."""
    store = open_store(root)
    out = {}
    for key in keys:
        shard = open_shard(store.unit_dir("scenes.simulate", key))
        attrs = read_shard_attrs(shard)
        scene_of = np.asarray(shard["images/scene_index"][...])
        off = np.asarray(shard["images/grasp_offsets"][...])
        g = read_all_grasps(shard)
        for j, s in enumerate(scene_of):
            rec = attrs.scenes[int(s)]
            first = next((int(n.split()[1].split("-")[0]) for n in rec.notes if n.startswith("images ")), 0)
            number = first + int(np.sum(scene_of[:j] == s))
            img = {name: np.asarray(shard[f"images/{name}"][j]) for name in ("depth_clean", "depth_noisy",
                                                                              "segmentation", "T_world_cam")}
            img.update({f"grasps/{k}": v[off[j]:off[j + 1]] for k, v in g.items()})
            out[(rec.scene_id, number)] = img
    return out


@pytest.mark.parametrize(("preset", "per_unit"), [("gpnet-tabletop", 100), ("vgdset", 2)])
def test_tabletop_preset_runs_checks_and_labels(tmp_path, preset, per_unit):
    # vgdset: 2 units of one pose each (2 + 1 images); objects keep 1 stable pose, so the units of
    # the second slot are empty shards, which every reader below must take as they are
    # the duck keeps its shipped V-HACD pieces (coacd_refine: []): the hull refinement has tests of
    # its own, and here it would cost a CPU-minute of CoACD on the randomly scaled duck
    objects = {"max_per_set": 1, "coacd_refine": []} if per_unit >= 3 else \
        {"max_per_set": 1, "max_stable_poses": 1, "coacd_refine": []}
    over = {**SMALL, "objects": objects, "grasps": {"target_count": 30},
            "tabletop": {"images_per_pose": 3, "max_stable_poses": 2, "images_per_unit": per_unit}}
    cfg = load_config(preset, overrides=over)
    root = tmp_path / "root"
    report = run_stages_for_test(root, cfg)
    assert report.failed == 0
    store = open_store(root)
    keys = store.committed_keys("scenes.simulate")
    assert sorted(keys) == sorted(list_units(cfg)) and any("duck" in k for k in keys)
    res = check_path(root, REGISTRY)
    assert not res.violations, res.violations[:5]
    deep = check_deep(root)
    assert not deep.violations, deep.violations[:5]       # the image shows the object where the labels put it
    n_pos = n_all = 0
    for key in keys:
        shard = open_shard(store.unit_dir("scenes.simulate", key))
        attrs = read_shard_attrs(shard)
        assert all(s.furniture_id == SUPPORT_ID and len(s.object_ids) == 1 for s in attrs.scenes)
        # per_unit 100: both slots of an object in one unit, 3 images each; per_unit 2: one slot, 2 + 1 images
        per_scene = 3 if per_unit >= 3 else (2 if key.endswith("-00") else 1)
        assert len(attrs.scenes) <= (2 if per_unit >= 3 else int("-p00-" in key))   # slot 1: empty
        assert shard["images/depth_clean"].shape[0] == per_scene * len(attrs.scenes)
        g = read_all_grasps(shard)
        n_all += len(g["success"])
        n_pos += int(g["success"].sum())
        if preset == "gpnet-tabletop":
            assert (g["eps_fc"][g["success"]] >= cfg.grasps.fc_threshold).all()
        else:
            assert (g["beta"] <= np.pi / 2 + 1e-5).all()                    # the flip rule
            assert (g["orientation_index"] == 0).all()
    assert n_all > 50 and 0 < n_pos < n_all
    # the training loader's views read the tabletop shards as they are
    view = "gpnetplus" if preset == "gpnet-tabletop" else "vgqcnn"
    ds = GraspDataset(str(root), "train", view=view)
    item = ds[0]
    if view == "gpnetplus":
        g0 = read_all_grasps(open_shard(store.unit_dir("scenes.simulate", item["shard"])))
        off = np.asarray(open_shard(store.unit_dir("scenes.simulate", item["shard"]))["images/grasp_offsets"][...])
        rows = slice(int(off[0]), int(off[1]))
        uv, depth = g0["uv"][rows], item["depth"]
        # the success labels: stored successes whose noisy depth meets the visible contact (the loader's rule)
        meets = np.abs(depth[uv[:, 1], uv[:, 0]].astype(np.float64) - g0["contact_depth"][rows].astype(np.float64)) \
            <= MAX_CONTACT_ERROR_M
        assert int(item["success"].sum()) == int((g0["success"][rows] & meets).sum())
        assert item["input"].shape == (3, 120, 160)
    else:
        assert len(ds) == n_all and item["image"].shape == (32, 32)
    if per_unit < 3:
        n_images = sum(open_shard(store.unit_dir("scenes.simulate", k))["images/depth_clean"].shape[0] for k in keys)
        assert compute_stats(root)["splits"]["train"]["images"] == n_images
        assert export_dataset(root, tmp_path / "export") == {"train": n_images}
        # the same images and labels whatever the unit size: one unit per object instead of 2 per pose
        root2 = copy_root(root, tmp_path / "root2")
        cfg2 = load_config(preset, overrides={**over, "tabletop": {**over["tabletop"], "images_per_unit": 100}})
        run_stages_for_test(root2, cfg2, stages=["scenes.simulate"])
        assert set(list_units(cfg2)) <= set(open_store(root2).committed_keys("scenes.simulate"))
        a, b = _images_by_scene(root, list_units(cfg)), _images_by_scene(root2, list_units(cfg2))
        assert sorted(a) == sorted(b) and len(a) == 3 * len({s for s, _ in a})
        for k in a:
            for name in a[k]:
                np.testing.assert_array_equal(a[k][name], b[k][name], err_msg=f"{k} {name}")
