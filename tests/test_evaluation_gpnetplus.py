"""gpnetplus: output maps -> proposals in the camera frame; an FCN trained through ``training/`` and
evaluated through the plugin interface (the recipe of training/README.md)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from homegrasp.schemas.conventions import (
    canonical_quat,
    deproject,
    intrinsic_matrix,
    matrix_to_quat,
    project,
    quat_to_matrix,
)
from homegrasp.stages.evaluation.proposers.base import load_proposer
from homegrasp.stages.evaluation.proposers.gpnetplus import proposals_from_maps
from homegrasp.training.views import visible_first


def test_maps_to_proposals_put_the_tcp_behind_the_visible_contact():
    H, W = 30, 40
    K = intrinsic_matrix(50.0, 52.0, 19.7, 15.2)
    depth = np.full((H, W), 0.8, np.float32)
    depth[:, :3] = 0.0                                   # invalid pixels never propose
    gc = np.zeros((H, W))
    gc[10, 12], gc[11, 13] = 0.9, 0.5                    # 0.5 is suppressed by its stronger neighbour
    gc[25, 30] = 0.6
    gc[5, 1] = 1.0                                       # invalid depth
    R = Rotation.from_euler("xyz", [0.4, -0.3, 1.1]).as_matrix()
    quat = np.zeros((4, H, W))
    quat[:, :, :] = canonical_quat(matrix_to_quat(R))[:, None, None]
    width = np.full((H, W), 0.5)
    props = proposals_from_maps(gc, quat, width, depth, K, 0.08, threshold=0.29, nms_px=5, max_proposals=10)
    assert [round(p.quality, 3) for p in props] == [0.9, 0.6]
    best = props[0]
    assert np.allclose(best.T_cam_grasp[:3, :3], R) and best.width_m == pytest.approx(0.04)
    contact = deproject(np.array([12.0, 10.0]), np.array(0.8), K)
    offset = best.T_cam_grasp[:3, 3] - contact
    assert np.linalg.norm(offset) == pytest.approx(0.02)                 # half the width
    assert abs(abs(offset @ R[:, 0]) - 0.02) < 1e-6                      # along the closing axis (float32 depth)
    assert offset @ contact > 0                                          # away from the camera
    assert proposals_from_maps(gc, quat, width, depth, K, 0.08, 0.95, 5, 10) == []


def test_label_maps_of_a_real_dataset_decode_to_the_stored_grasps(tiny_dataset):
    """A perfectly trained network (the loader's own targets as its maps) decodes through the proposer to
    the stored grasps: the same rotation and width, and the TCP within the projection's 1 cm of the stored
    one (the visible contact is only that close to its pixel's de-projection), from the clean depth and,
    for the success labels the loader keeps, from the noisy input. A wrong sign of the closing axis, a
    missing or doubled w/2 or a wrong frame would put it >= w/2 (>= 1.5 cm here) off. About half the
    stored rotations have x pointing from the hidden contact to the visible one: the loader turns them."""
    from bench.label_maps import label_roundtrip

    clean = label_roundtrip(str(tiny_dataset), "train", None, depth="clean")
    assert len(clean["tcp_error_m"]) == clean["stored_successes"][0] > 20     # every stored success decoded
    assert clean["tcp_error_m"].max() < 0.0101 and np.median(clean["tcp_error_m"]) < 0.006
    assert clean["rotation_error_rad"].max() < 1e-5 and clean["width_error_m"].max() < 1e-6
    assert 0.2 < clean["turned"].mean() < 0.8
    noisy = label_roundtrip(str(tiny_dataset), "train")
    assert len(noisy["tcp_error_m"]) >= 10
    assert noisy["tcp_error_m"].max() < 0.016 and np.median(noisy["tcp_error_m"]) < 0.008
    assert noisy["rotation_error_rad"].max() < 1e-5
    # without the loader's rule, labels on silhouette pixels whose noisy depth is the background decode
    # centimetres off the object
    unfiltered = label_roundtrip(str(tiny_dataset), "train", None)
    assert len(unfiltered["tcp_error_m"]) > len(noisy["tcp_error_m"])
    assert np.mean(unfiltered["tcp_error_m"] > 0.02) > 0.1


def test_labels_turn_the_closing_axis_to_point_from_the_visible_contact():
    R = Rotation.from_euler("xyz", [0.3, 0.2, -0.7]).as_matrix()
    tcp = np.array([0.05, -0.02, 0.7])
    w = 0.06
    q = canonical_quat(matrix_to_quat(R))
    q_turned = canonical_quat(matrix_to_quat(R @ np.diag([-1.0, -1.0, 1.0])))       # the same grasp, jaws swapped
    out = visible_first(np.stack([q, q_turned]), np.stack([tcp, tcp]), np.array([w, w]))
    assert np.allclose(np.abs(np.sum(out * out[0], axis=1)), 1.0, atol=1e-6)        # one frame for both
    x = quat_to_matrix(out[0])[:, 0]
    assert np.linalg.norm(tcp - 0.5 * w * x) < np.linalg.norm(tcp + 0.5 * w * x)   # x leaves the visible contact
    # the decoder reads a backwards x as the turned grasp: both maps give one TCP, behind the visible contact
    H, W = 100, 100
    K = intrinsic_matrix(300.0, 300.0, 49.5, 49.5)
    visible = tcp - 0.5 * w * x
    u, v = np.round(project(visible, K)).astype(int)
    depth = np.full((H, W), visible[2], np.float32)
    tcps = []
    for qq in (out[0], q_turned if np.abs(q_turned @ out[0]) < 0.5 else q):
        gc, quat, nu = np.zeros((H, W)), np.zeros((4, H, W)), np.full((H, W), w / 0.08)
        gc[v, u], quat[:, v, u] = 1.0, qq
        (p,) = proposals_from_maps(gc, quat, nu, depth, K, 0.08, 0.29, 3, 5)
        tcps.append(p.T_cam_grasp[:3, 3])
        assert np.allclose(p.T_cam_grasp[:3, 0], x, atol=1e-6)
    assert np.allclose(tcps[0], tcps[1]) and np.linalg.norm(tcps[0] - tcp) < 0.003   # pixel centre vs contact


def test_training_subsets_are_nested_and_spread_by_a_seeded_permutation():
    from homegrasp.training.gpnetplus_model import image_order

    assert image_order(7).tolist() == list(range(7))                       # no seed: the loader's order
    a = image_order(1000, 0)
    assert sorted(a.tolist()) == list(range(1000)) and np.array_equal(a, image_order(1000, 0))
    assert not np.array_equal(a, image_order(1000, 1))
    # the first 250 of a split sorted by object come from all over it, not from its first objects
    assert a[:250].max() > 900 and a[:250].min() < 100


def test_bench_unit_keys_do_not_depend_on_where_the_repository_sits(tmp_path):
    """Two copies of the bench in two places name label-maps and the checkpoints under their default root
    alike, so their evaluation units have the same keys (proposer_slug hashes spec and options)."""
    import importlib.util
    import shutil
    import sys
    from pathlib import Path

    from homegrasp.stages.evaluation.proposers.base import proposer_slug

    bench = Path(__file__).resolve().parents[1] / "bench"
    slugs = []
    for where in ("a", "b/deeper"):
        copy = tmp_path / where / "repo" / "bench"
        copy.mkdir(parents=True)
        for name in ("learnability.py", "label_maps.py"):
            shutil.copy(bench / name, copy / name)
        spec = importlib.util.spec_from_file_location(f"learnability_{len(slugs)}", copy / "learnability.py")
        mod = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = mod                     # the module's dataclasses look themselves up there
        try:
            spec.loader.exec_module(mod)
        finally:
            del sys.modules[spec.name]
        root = copy / "results" / "learnability"
        trained = {250: {"checkpoint": str(root / "train-p" / "n250" / "checkpoint.npz")}}
        props = mod.proposers(trained, {"checkpoint": str(root / "train-p" / "untrained" / "checkpoint.npz")})
        assert props["label-maps"][0] == "bench/label_maps.py:make_proposer"
        assert props["n250"][1]["checkpoint"] == "bench/results/learnability/train-p/n250/checkpoint.npz"
        slugs.append({k: proposer_slug(*v) for k, v in props.items()})
    assert slugs[0] == slugs[1]


def test_pixels_outside_the_input_depth_range_are_not_proposed():
    """The jet input gives every pixel beyond depth_range the colour of its end and training labels none of
    them: the proposer decodes only pixels inside the range (a network scored the far floor highest)."""
    from homegrasp.stages.evaluation.proposers.base import proposer_salt

    K = np.array([[500.0, 0, 32], [0, 500.0, 24], [0, 0, 1]])
    depth = np.full((48, 64), 0.6)
    depth[:4] = 1.7                                        # the far floor at the top rows
    gc = np.full((48, 64), 0.1)
    gc[2, 10], gc[30, 40] = 0.9, 0.5
    quat = np.zeros((4, 48, 64))
    quat[0] = 1.0
    width = np.full((48, 64), 0.5)
    args = (gc, quat, width, depth, K, 0.08, 0.29, 11, 10)
    assert len(proposals_from_maps(*args)) == 2            # without a range: the far pixel first
    kept = proposals_from_maps(*args, depth_range=(0.2, 1.5))
    assert len(kept) == 1 and kept[0].quality == pytest.approx(0.5)
    assert '"version": 2' in proposer_salt("gpnetplus", {"checkpoint": "x.npz"})   # its trials re-run
    assert "version" not in proposer_salt("oracle")                                # the others' do not


def test_checkpoint_or_model_is_required():
    with pytest.raises(ValueError, match="exactly one of checkpoint"):
        load_proposer("gpnetplus")


@pytest.mark.slow
def test_bench_trains_and_evaluates_on_its_code_path(tiny_dataset, tmp_path):
    """bench/learnability.py's steps on the tiny dataset: ``homegrasp train-gpnetplus`` (crops, flips,
    depth noise, training log and its plot), the untrained network, the re-run that skips, then
    ``homegrasp evaluate --proposer gpnetplus`` of the checkpoint on one scene, end to end."""
    pytest.importorskip("torch")
    from bench.learnability import Budget, evaluate, label_diagnostics, proposers, train
    from homegrasp.training import GraspDataset
    from homegrasp.training.gpnetplus_model import load_checkpoint, predict_maps, read_train_log

    log = tmp_path / "bench.log"
    budget = Budget(steps=30, batch=2, crop=64, widths="8,8", val_images=2, val_split="train")   # tiny: no val
    meta = train(tmp_path, "tiny", tiny_dataset, 6, budget, "cpu", log)
    ckpt = tmp_path / "train-tiny" / "n6" / "checkpoint.npz"
    assert meta["checkpoint"] == str(ckpt) and meta["images"] == 6 and meta["cpu_s_train_loop"] > 0
    with np.load(ckpt, allow_pickle=False) as data:      # a plain NPZ: no pickled objects
        assert "__arch__" in data.files
    tl = read_train_log(tmp_path / "train-tiny" / "n6" / "log.json")
    assert tl["images"] == 6 and len(tl["step_loss"]) == 30 and len(tl["step_config"]) == 30
    assert np.mean(tl["step_loss"][-5:]) < np.mean(tl["step_loss"][:5])     # it learns
    assert tl["epochs"][-1]["steps"] == 30 and tl["epochs"][-1]["val"] is not None   # validation after the last epoch
    assert set(tl["epochs"][-1]["val"]) == {"loss", "success", "negative", "config"}
    assert (tmp_path / "train-tiny" / "n6" / "log.png").stat().st_size > 0
    mtime = ckpt.stat().st_mtime_ns
    assert train(tmp_path, "tiny", tiny_dataset, 6, budget, "cpu", log) == meta        # finished: skipped
    assert ckpt.stat().st_mtime_ns == mtime
    untrained = train(tmp_path, "tiny", tiny_dataset, None, budget, "cpu", log)
    assert load_checkpoint(untrained["checkpoint"]).arch == {"kind": "unet", "widths": [8, 8], "norm": "batch"}

    item = GraspDataset(str(tiny_dataset), "train")[0]
    a, b = predict_maps(load_checkpoint(ckpt), item["input"]), predict_maps(load_checkpoint(ckpt), item["input"])
    assert all(np.array_equal(x, y) for x, y in zip(a, b)) and a[0].shape == item["depth"].shape
    diag = label_diagnostics(str(ckpt), [item], threshold=0.0)
    assert diag["images"] == 1 and diag["top_peaks"] == 5 and sum(diag["top_peaks_at"].values()) == pytest.approx(1.0)
    assert diag["success_pixels"] == int(item["success"].sum())

    props = proposers({6: meta}, untrained)
    assert set(props) == {"oracle", "label-maps", "antipodal-depth", "untrained", "n6",
                          "antipodal-depth+check", "n6+check", "untrained+check"}
    assert props["n6+check"] == ("gpnetplus", {**props["n6"][1], "depth_check": True, "depth_check_thickness_m": 0.03})
    # 30 steps: accept any confidence; the checkpoint as the bench runs it, and with the depth check
    one = {k: ("gpnetplus", {**props[k][1], "threshold": 0.0}) for k in ("n6", "n6+check")}
    small = ["objects.sets=[pybullet-household]", "objects.max_per_set=3", "grasps.target_count=30",
             "evaluation.object_split=all", "evaluation.objects_per_scene=[3]"]
    ev = evaluate(tmp_path, "tabletop", 1, 1, one, log, small)
    r = ev["n6"]
    assert r["slug"].startswith("gpnetplus-") and r["scenes"] == 1 and r["attempts"] >= 1
    assert r["proposals_per_view"] > 0 and sum(r["attempt_shares"].values()) == pytest.approx(1.0)
    assert r["gsr"]["value"] is not None
    c = ev["n6+check"]
    assert c["slug"] != r["slug"] and c["scenes"] == 1       # its own units, on the same scene
    assert c["attempts"] == 0 or sum(c["attempt_shares"].values()) == pytest.approx(1.0)
