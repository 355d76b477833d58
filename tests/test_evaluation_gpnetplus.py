"""gpnetplus: output maps -> proposals in the camera frame; an FCN trained through ``training/`` and
evaluated through the plugin interface (the recipe of training/README.md)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from homegrasp.schemas.config import load_config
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
def test_train_then_evaluate_recipe(tiny_dataset, tmp_path):
    """training/README.md: ``homegrasp train-gpnetplus`` then ``evaluate --proposer gpnetplus``."""
    pytest.importorskip("torch")
    from typer.testing import CliRunner

    from homegrasp.cli.app import app
    from homegrasp.pipeline.io.evaluation import read_trials
    from homegrasp.pipeline.store import open_store
    from homegrasp.training import GraspDataset
    from homegrasp.training.gpnetplus_model import load_checkpoint, predict_maps

    from stage_runs import run_stages_for_test

    ckpt = tmp_path / "fcn.npz"
    res = CliRunner().invoke(app, ["train-gpnetplus", str(tiny_dataset), "-o", str(ckpt), "--images", "6",
                                   "--steps", "30"])
    assert res.exit_code == 0, res.output
    first, last = (float(x) for x in res.output.split("loss ")[1].split(";")[0].split(" -> "))
    assert last < first
    with np.load(ckpt, allow_pickle=False) as data:      # a plain NPZ: no pickled objects
        assert "__arch__" in data.files
    item = GraspDataset(str(tiny_dataset), "train")[0]
    a, b = predict_maps(load_checkpoint(ckpt), item["input"]), predict_maps(load_checkpoint(ckpt), item["input"])
    assert all(np.array_equal(x, y) for x, y in zip(a, b)) and a[0].shape == item["depth"].shape

    cfg = load_config("tiny", overrides={
        "objects": {"sets": ["pybullet-household"], "max_per_set": 3}, "grasps": {"target_count": 30},
        "furniture": {"n_tables": 0, "n_shelves": 0},
        "evaluation": {"setup": "tabletop", "n_scenes": 1, "object_split": "all", "objects_per_scene": [3],
                       "proposer": "gpnetplus", "proposer_options": {"checkpoint": str(ckpt), "threshold": 0.0}}})
    rep = run_stages_for_test(tmp_path / "eval", cfg, stages=["objects.prepare", "objects.grasps", "furniture.annotate",
                                                              "evaluation.scenes", "evaluation.trials"])
    assert rep.failed == 0
    store = open_store(tmp_path / "eval")
    (key,) = store.committed_keys("evaluation.trials")
    log = read_trials(store.unit_dir("evaluation.trials", key))
    assert key.startswith("gpnetplus-") and log.proposer == "gpnetplus"
    assert log.attempts and log.attempts[0].n_proposals > 0 and log.attempts[0].outcome is not None
