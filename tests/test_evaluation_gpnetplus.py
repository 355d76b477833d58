"""gpnetplus: output maps -> proposals in the camera frame; an FCN trained through ``training/`` and
evaluated through the plugin interface (the recipe of training/README.md)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from homegrasp.schemas.conventions import canonical_quat, deproject, intrinsic_matrix, matrix_to_quat
from homegrasp.stages.evaluation.proposers.base import load_proposer
from homegrasp.stages.evaluation.proposers.gpnetplus import proposals_from_maps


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
    assert load_checkpoint(untrained["checkpoint"]).arch == {"kind": "unet", "widths": [8, 8]}

    item = GraspDataset(str(tiny_dataset), "train")[0]
    a, b = predict_maps(load_checkpoint(ckpt), item["input"]), predict_maps(load_checkpoint(ckpt), item["input"])
    assert all(np.array_equal(x, y) for x, y in zip(a, b)) and a[0].shape == item["depth"].shape
    diag = label_diagnostics(str(ckpt), [item], threshold=0.0)
    assert diag["images"] == 1 and diag["top_peaks"] == 5 and sum(diag["top_peaks_at"].values()) == pytest.approx(1.0)
    assert diag["success_pixels"] == int(item["success"].sum())

    props = proposers({6: meta}, untrained)
    assert set(props) == {"oracle", "antipodal-depth", "untrained", "n6"}
    one = {"n6": ("gpnetplus", {**props["n6"][1], "threshold": 0.0})}   # 30 steps: accept any confidence
    small = ["objects.sets=[pybullet-household]", "objects.max_per_set=3", "grasps.target_count=30",
             "evaluation.object_split=all", "evaluation.objects_per_scene=[3]"]
    ev = evaluate(tmp_path, "tabletop", 1, 1, one, log, small)
    r = ev["n6"]
    assert r["slug"].startswith("gpnetplus-") and r["scenes"] == 1 and r["attempts"] >= 1
    assert r["proposals_per_view"] > 0 and sum(r["attempt_shares"].values()) == pytest.approx(1.0)
    assert r["gsr"]["value"] is not None
