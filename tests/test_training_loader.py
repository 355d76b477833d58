"""training/: jet colour map, GP-net+ targets, VGQ-CNN crops, fast image reads, balanced views, loss, torch."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib
import numpy as np
import pytest
import zarr

from homegrasp.pipeline.io.zarr_groups import read_group, write_group
from homegrasp.schemas.config import load_config
from homegrasp.schemas.conventions import matrix_to_quat, quat_to_matrix
from homegrasp.schemas.shard import SHARD_LAYOUT, SceneRecord, ShardAttrs
from homegrasp.training.colormap import depth_to_jet, jet, jet_chw
from homegrasp.training.fastread import ImageStackReader
from homegrasp.training.loader import GraspDataset
from homegrasp.training.losses import gpnetplus_loss_numpy
from homegrasp.training.views import vgqcnn_crop

from stage_runs import run_stages_for_test

FIXTURE = str(Path(__file__).resolve().parent / "dataset_fixtures.py")
H, W = 6, 8


def _rng(seed):
    return np.random.Generator(np.random.PCG64(seed))


def test_jet_is_matplotlib_jet_exactly():
    rng = _rng(0)
    for dtype in (np.float32, np.float64):
        x = rng.uniform(0.0, 1.0, 20000).astype(dtype)
        x[:6] = [0.0, 1.0, 0.5, 255 / 256, 1 / 256, 0.125]
        ref = matplotlib.colormaps["jet"](x, bytes=True)[:, :3]
        assert np.array_equal(jet(x), ref)
        assert np.array_equal(jet_chw(x.reshape(100, 200)), ref.reshape(100, 200, 3).transpose(2, 0, 1))
    assert jet(np.array([0.0]))[0].tolist() == [0, 0, 127]      # near / invalid: dark blue
    assert jet(np.array([1.0]))[0].tolist() == [127, 0, 0]      # far: dark red


def _tiny_root(tmp_path: Path) -> tuple[Path, dict]:
    """One shard, one image 6 × 8, five grasp records with known values (incl. two pixel collisions)."""
    depth = np.full((1, H, W), 0.8, dtype=np.float32)
    depth[0, 0, :] = 0.0          # invalid row
    depth[0, 5, :] = 1.7          # beyond 1.5 m
    depth[0, 4, 0] = 0.1          # nearer than 0.2 m
    seg = np.full((1, H, W), 2, dtype=np.uint16)
    seg[0, 5, :] = 1
    seg[0, 1:4, 2:6] = 3          # instance 0
    seg[0, 2:4, 6] = 4            # instance 1
    # grasps: (u, v), success, psi, width, quaternion
    uv = np.array([[2, 1], [3, 1], [4, 2], [4, 2], [5, 3], [5, 3], [6, 2]])
    success = np.array([True, False, True, True, False, True, False])
    psi = np.array([0.1, 0.2, 0.5, 0.3, 0.1, 0.9, 0.4])
    width = np.array([0.04, 0.05, 0.02, 0.06, 0.01, 0.03, 0.07])
    quat = np.zeros((7, 4))
    quat[:, 0] = np.cos(0.1 * np.arange(7))
    quat[:, 3] = np.sin(0.1 * np.arange(7))
    K = np.array([[6.0, 0, 3.5], [0, 6.0, 2.5], [0, 0, 1]])
    contact = np.stack([(uv[:, 0] - 3.5) * 0.8 / 6, (uv[:, 1] - 2.5) * 0.8 / 6, np.full(7, 0.8)], 1)
    x_axis = np.stack([np.cos(0.2 * np.arange(7)), np.sin(0.2 * np.arange(7)), np.zeros(7)], 1)   # of quat
    tcp = contact + 0.5 * width[:, None] * x_axis
    arrays = {
        "scenes/object_offsets": np.array([0, 2]), "scenes/object_pose": np.repeat(np.eye(4)[None], 2, 0),
        "scenes/object_scale": np.ones(2),
        "images/depth_clean": depth, "images/depth_noisy": depth, "images/segmentation": seg,
        "images/intrinsics": K[None], "images/T_world_cam": np.eye(4)[None], "images/scene_index": np.array([0]),
        "images/grasp_offsets": np.array([0, 7]),
        "grasps/uv": uv, "grasps/quat_cam": quat, "grasps/tcp_cam": tcp, "grasps/width": width,
        "grasps/success": success, "grasps/psi": psi, "grasps/beta": psi, "grasps/contact_depth": np.full(7, 0.8),
        "grasps/eps_fc": np.full(7, 0.5), "grasps/instance": np.array([0, 0, 0, 0, 0, 0, 1]),
        "grasps/grasp_index": np.arange(7), "grasps/run_index": np.zeros(7, int), "grasps/orientation_index": np.zeros(7, int),
        "grasps/outcomes": np.zeros((7, 12), np.uint8), "grasps/noisy_valid": np.ones(7, dtype=bool),
    }
    scene = SceneRecord(scene_id="s0", split="train", furniture_id="f", seed_entropy=[0], object_ids=["a", "b"],
                        n_objects_requested=2)
    attrs = ShardAttrs(schema_version="1", unit_key="train-00000", scenes=[scene], image_width=W, image_height=H)
    root = tmp_path / "tiny"
    zarr.open_group(str(root), mode="w", zarr_format=3).attrs["config"] = {"gripper": {"max_opening_m": 0.08}}
    write_group(root / "scenes.simulate" / "train-00000", SHARD_LAYOUT, arrays, attrs.model_dump(mode="json"))
    done = root / "_homegrasp" / "done" / "scenes.simulate"
    done.mkdir(parents=True)
    (done / "train-00000.json").write_text(json.dumps({"stage": "scenes.simulate", "key": "train-00000"}))
    return root, arrays


def test_gpnetplus_targets_match_hand_computed(tmp_path):
    root, arrays = _tiny_root(tmp_path)
    ds = GraspDataset(str(root), "train")
    assert len(ds) == 1 and ds.max_opening_m == 0.08
    item = ds[0]
    exp_success = np.zeros((H, W), bool)
    exp_success[1, 2] = exp_success[2, 4] = exp_success[3, 5] = True
    assert np.array_equal(item["success"], exp_success)
    exp_neg = np.zeros((H, W), bool)
    exp_neg[1:5, :] = True                      # valid depth (0.8 m) rows 1-4 ...
    exp_neg[4, 0] = False                       # ... except the 0.1 m pixel (outside the bounds)
    exp_neg[1:4, 2:6] = False                   # object pixels are not background
    exp_neg[2:4, 6] = False
    exp_neg[1, 3] = True                        # tested failure on instance 0
    exp_neg[2, 6] = True                        # tested failure on instance 1
    assert np.array_equal(item["negative"], exp_neg)
    q = arrays["grasps/quat_cam"].astype(np.float32)
    exp_quat = np.zeros((4, H, W), np.float32)
    exp_width = np.zeros((H, W), np.float32)
    # winners: row 0 at (2,1); row 1 at (3,1); row 3 (psi 0.3 < 0.5) at (4,2); row 5 (success) at (5,3); row 6
    tcp, w = arrays["grasps/tcp_cam"], arrays["grasps/width"]
    for r in (0, 1, 3, 5, 6):
        u, v = arrays["grasps/uv"][r]
        R = quat_to_matrix(q[r])
        # x must leave the visible (nearer) contact: else the same grasp turned 180° about z
        if np.linalg.norm(tcp[r] + 0.5 * w[r] * R[:, 0]) < np.linalg.norm(tcp[r] - 0.5 * w[r] * R[:, 0]):
            R = R @ np.diag([-1.0, -1.0, 1.0])
        exp_quat[:, v, u] = matrix_to_quat(R)
        exp_width[v, u] = np.float32(arrays["grasps/width"][r] / 0.08)
    assert np.allclose(item["quat"], exp_quat, atol=1e-6)
    assert not np.allclose(item["quat"][:, 1, 2], q[0])      # row 0's x pointed from hidden to visible: turned
    assert np.array_equal(item["width"], exp_width)
    level = np.clip((arrays["images/depth_noisy"][0] - np.float32(0.2)) / (np.float32(1.5) - np.float32(0.2)),
                    0, 1).astype(np.float32)
    exp_rgb = matplotlib.colormaps["jet"](level, bytes=True)[..., :3].transpose(2, 0, 1)
    assert np.array_equal(item["input"], exp_rgb)
    assert item["input"][:, 0, 0].tolist() == [0, 0, 127]   # invalid depth -> the bottom of the map
    assert np.array_equal(depth_to_jet(arrays["images/depth_noisy"][0]), exp_rgb.transpose(1, 2, 0))
    # configurable bounds (GP-net's [0.4, 1.4]) change the input, not the labels
    gp = GraspDataset(str(root), "train", depth_range=(0.4, 1.4))[0]
    assert not np.array_equal(gp["input"], item["input"]) and np.array_equal(gp["success"], item["success"])


def test_fast_image_reads_equal_zarr(tmp_path):
    rng = _rng(2)
    from dataset_fixtures import make_shard

    arrays, attrs = make_shard(rng, "train-00000", "train", n_scenes=3, images_per_scene=3, H=12, W=16)
    path = tmp_path / "shard"
    write_group(path, SHARD_LAYOUT, arrays, attrs, images_per_shard=4)   # 9 images: shards of 4, 4, 1
    import fsspec

    g = read_group(path)
    for name in ("images/depth_noisy", "images/segmentation"):
        fast = ImageStackReader(g[name], fsspec.filesystem("file"), str(path / name))
        slow = ImageStackReader(g[name])                                   # no fs: zarr path
        assert fast._plan is not None and slow._plan is None
        for m in range(9):
            a, b = fast[m], slow[m]
            assert a.dtype == b.dtype == arrays[name].dtype and np.array_equal(a, arrays[name][m])
            assert np.array_equal(b, arrays[name][m])


def test_vgqcnn_crop_and_alignment():
    K = np.array([[100.0, 0, 50.0], [0, 100.0, 40.0], [0, 0, 1]])
    vv, uu = np.mgrid[0:80, 0:100]
    depth = (0.5 + 0.001 * uu + 0.01 * vv).astype(np.float32)
    tcp = np.array([0.0, 0.0, 0.5])                        # projects to (50, 40)
    q_id = np.array([1.0, 0, 0, 0])                        # x_grasp = x_cam: already horizontal
    crop, q, theta = vgqcnn_crop(depth, K, tcp, q_id, crop_px=32, out_px=32)
    assert theta == pytest.approx(0.0) and np.allclose(q, q_id)
    offs = np.arange(32) - 16                              # TCP pixel at output (16, 16)
    assert np.array_equal(crop, depth[40 + offs][:, 50 + offs]) and crop[16, 16] == depth[40, 50]
    # closing axis along image +v (rotation of 90° about the optical axis): aligned crop is rotated
    q90 = np.array([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
    crop90, q_al, theta90 = vgqcnn_crop(depth, K, tcp, q90, crop_px=32, out_px=32)
    assert theta90 == pytest.approx(np.pi / 2)
    assert np.allclose(quat_to_matrix(q_al)[:, 0], [1, 0, 0], atol=1e-6)   # x horizontal in the aligned frame
    assert np.allclose(q_al, [1, 0, 0, 0], atol=1e-6)
    # in the aligned crop, moving right follows +v of the source image: depth grows by 0.01 per pixel
    assert np.allclose(np.diff(crop90[16, :]), 0.01, atol=1e-5)
    raw, _, _ = vgqcnn_crop(depth, K, tcp, q90, crop_px=32, out_px=32, align=False)
    assert np.allclose(np.diff(raw[16, :]), 0.001, atol=1e-5)
    # 3x down-sampling: a 96 px crop samples every third source pixel
    big, _, _ = vgqcnn_crop(depth, K, tcp, q_id, crop_px=96, out_px=32)
    assert np.allclose(np.diff(big[16, 5:-5]), 0.003, atol=1e-5)


def _fixture_root(tmp_path: Path) -> Path:
    root = tmp_path / "root"
    cfg = load_config("tiny", overrides={"balance": {"beta_bin_deg": 30, "phi_bin_deg": 90, "min_cell_records": 3}})
    run_stages_for_test(root, cfg, stages=["scenes.simulate", "dataset.balance"], plugins=(FIXTURE,))
    return root


def test_views_on_engine_root_and_balanced_selection(tmp_path):
    root = _fixture_root(tmp_path)
    full = GraspDataset(str(root), "train")
    assert len(full) == 8 and full.max_opening_m == 0.08          # tiny preset: 2 shards × 2 scenes × 2 images
    bal = GraspDataset(str(root), "train", balanced="default")
    from homegrasp.pipeline.io.balance import read_selection
    from homegrasp.pipeline.store import open_store

    cols, attrs = read_selection(open_store(root).unit_dir("dataset.balance", "default.train"))
    assert 0 < len(bal) <= len(full)
    n_grasp_pixels = 0
    for i in range(len(bal)):
        it = bal[i]
        s = attrs.shard_keys.index(it["shard"])
        rows = cols["grasp_row"][(cols["shard"] == s) & (cols["image_row"] == it["image_row"])]
        uv = np.asarray(read_group(open_store(root).unit_dir("scenes.simulate", it["shard"]))["grasps/uv"][...])[rows]
        marked = np.zeros_like(it["success"])
        marked[uv[:, 1], uv[:, 0]] = True
        labelled = (it["quat"] != 0).any(axis=0)
        assert np.array_equal(labelled, marked)                      # exactly the selected grasps are labelled
        n_grasp_pixels += int(marked.sum())
    assert n_grasp_pixels == attrs.n_records_after
    vgq = GraspDataset(str(root), "train", view="vgqcnn", balanced="default")
    assert len(vgq) == attrs.n_records_after
    item = vgq[0]
    assert item["image"].shape == (32, 32) and item["image"].dtype == np.float32
    assert item["quat"].shape == (4,) and abs(np.linalg.norm(item["quat"]) - 1) < 1e-5 and item["quat"][0] >= 0
    g = read_group(open_store(root).unit_dir("scenes.simulate", item["shard"]))
    tcp = np.asarray(g["grasps/tcp_cam"][...])[item["grasp_row"]]
    assert item["z"] == pytest.approx(np.linalg.norm(tcp))
    with pytest.raises(FileNotFoundError):
        GraspDataset(str(root), "train", balanced="nope")
    url = GraspDataset(root.resolve().as_uri(), "train")                # an fsspec URL reads the same
    a, b = url[3], full[3]
    assert all(np.array_equal(a[k], b[k]) for k in ("input", "success", "negative", "quat", "width"))


def test_gpnetplus_loss_on_hand_made_tensors():
    success = np.array([[True, False], [False, False]])
    negative = np.array([[False, True], [False, False]])
    quat = np.zeros((4, 2, 2))
    quat[0] = 1.0
    width = np.array([[0.5, 0.0], [0.0, 0.0]])
    pred_quat = np.zeros((4, 2, 2))
    pred_quat[0], pred_quat[3] = np.cos(np.pi / 8), np.sin(np.pi / 8)   # 45° away: a = (2/π)(π/8) = 0.25
    pred_width = np.array([[0.4, 0.9], [0.1, 0.3]])
    pred_gc = np.array([[0.5, 0.2], [0.9, 0.7]])                       # (1, 0) and (1, 1): no label, ignored
    out = gpnetplus_loss_numpy(pred_gc, pred_quat, pred_width, success, negative, quat, width)
    gc = 1 - min(1, 2 * (0.25 + 0.1))                                   # 0.3
    l_succ, l_neg = (gc - 0.5) ** 2, 0.2 ** 2
    l_conf = 1 - np.cos(np.pi / 8) + 0.1 ** 2
    assert out["success"] == pytest.approx(l_succ) and out["negative"] == pytest.approx(l_neg)
    assert out["config"] == pytest.approx(l_conf)
    assert out["loss"] == pytest.approx(100 * l_succ + 1 * l_neg + 2 * l_conf)
    batched = gpnetplus_loss_numpy(*(np.stack([x, x]) for x in (pred_gc, pred_quat, pred_width, success,
                                                                negative, quat, width)))
    assert batched["loss"] == pytest.approx(out["loss"])                # batch mean of identical images
    perfect = gpnetplus_loss_numpy(np.where(success, 1.0, 0.0), quat, width, success, negative, quat, width)
    assert perfect["loss"] == pytest.approx(0.0, abs=1e-12)




def _torch():
    return pytest.importorskip("torch")


def test_torch_loss_matches_numpy():
    torch = _torch()
    from homegrasp.training.losses import gpnetplus_loss_torch

    rng = _rng(4)
    B = 2
    success = rng.random((B, 5, 6)) < 0.3
    negative = ~success & (rng.random((B, 5, 6)) < 0.5)
    quat = rng.normal(size=(B, 4, 5, 6))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    width = rng.random((B, 5, 6))
    preds = (rng.random((B, 5, 6)), rng.normal(size=(B, 4, 5, 6)), rng.random((B, 5, 6)))
    ref = gpnetplus_loss_numpy(*preds, success, negative, quat, width)
    t = gpnetplus_loss_torch(*(torch.from_numpy(p) for p in preds), torch.from_numpy(success),
                             torch.from_numpy(negative), torch.from_numpy(quat), torch.from_numpy(width))
    for k in ("loss", "success", "negative", "config"):
        assert float(t[k]) == pytest.approx(ref[k], rel=1e-9)


def _train_tiny_fcn(torch, batch, steps: int = 40) -> list[float]:
    """Train a 3-layer FCN (GP-net+ heads: grasp confidence, quaternion, width) on one batch."""
    from homegrasp.training.losses import gpnetplus_loss_torch

    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Conv2d(3, 16, 3, padding=1), torch.nn.ReLU(),
                              torch.nn.Conv2d(16, 16, 3, padding=1), torch.nn.ReLU(), torch.nn.Conv2d(16, 6, 1))
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    losses = []
    for _ in range(steps):
        y = net(batch["input"])
        gc, q, nu = torch.sigmoid(y[:, 0]), y[:, 1:5], torch.sigmoid(y[:, 5])
        out = gpnetplus_loss_torch(gc, q, nu, batch["success"], batch["negative"], batch["quat"], batch["width"])
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
        losses.append(float(out["loss"].detach()))
    return losses


def test_torch_dataset_items_in_process(tmp_path):
    """The fast-tier test of training.torch_dataset: items as tensors, or a clear ImportError without PyTorch."""
    from homegrasp.training import torch_dataset

    root = _fixture_root(tmp_path)
    if torch_dataset.torch is None:
        with pytest.raises(ImportError, match="PyTorch"):
            torch_dataset.TorchGraspDataset(str(root), "train")
        return
    ds = torch_dataset.TorchGraspDataset(str(root), "train")
    assert len(ds) == 8
    item = ds[0]
    assert item["input"].shape == (3, 24, 32) and item["input"].dtype == torch_dataset.torch.float32


@pytest.mark.slow
def test_torch_dataloader_workers_and_tiny_fcn_learns(tmp_path):
    torch = _torch()
    from torch.utils.data import DataLoader

    from homegrasp.training.torch_dataset import TorchGraspDataset

    root = _fixture_root(tmp_path)
    ds = TorchGraspDataset(str(root), "train")
    assert len(ds) == 8
    batches = list(DataLoader(ds, batch_size=4, num_workers=2, shuffle=False))
    assert len(batches) == 2 and batches[0]["input"].shape == (4, 3, 24, 32)
    assert batches[0]["input"].dtype == torch.float32 and float(batches[0]["input"].max()) <= 1.0
    single = ds[0]
    assert torch.equal(batches[0]["success"][0], single["success"])
    losses = _train_tiny_fcn(torch, batches[0])
    assert losses[-1] < 0.5 * losses[0]


@pytest.mark.slow
def test_tiny_fcn_learns_on_the_real_tiny_dataset(tiny_dataset):
    """A few dozen steps of a tiny FCN on real pipeline output: the GP-net+ loss decreases."""
    torch = _torch()
    from torch.utils.data import DataLoader

    from homegrasp.training.torch_dataset import TorchGraspDataset

    ds = TorchGraspDataset(str(tiny_dataset), "train")
    assert len(ds) >= 8
    batch = next(iter(DataLoader(ds, batch_size=8, num_workers=2, shuffle=False)))
    assert bool(batch["success"].any()) and bool(batch["negative"].any())
    losses = _train_tiny_fcn(torch, batch)
    assert losses[-1] < 0.7 * losses[0], losses
