"""GP-net+ training samples: mirror flips keep the grasp frame consistent with the image (an asymmetric
scene, principal point off the image centre), depth noise, crops, and the U-Net's output maps."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from homegrasp.schemas.conventions import canonical_quat, deproject, intrinsic_matrix, matrix_to_quat
from homegrasp.stages.evaluation.proposers.gpnetplus import proposals_from_maps
from homegrasp.training.augment import (
    MIRROR_CAMERA,
    AugmentConfig,
    CompactImage,
    dense_targets,
    disparity_noise,
    flip_columns,
    flip_quats,
    flip_sample,
    mirror_column,
    training_sample,
)

H, W = 30, 40
FX, CX = 50.0, 23.0      # principal column 3.5 px right of the image centre (19.5): a flip about the centre is wrong


def tilted_plane(a: float, b: float, cx: float = CX) -> np.ndarray:
    """Depth (m) of the plane z = a + b·X (camera frame) at every pixel: z = a / (1 - b (u - cx) / fx)."""
    u = np.arange(W)[None, :].repeat(H, 0)
    return (a / (1.0 - b * (u - cx) / FX)).astype(np.float64)


def _maps(depth: np.ndarray, pixels: list[tuple[int, int]], R: np.ndarray, nu: float):
    gc = np.zeros((H, W))
    quat = np.zeros((4, H, W))
    width = np.zeros((H, W))
    for k, (u, v) in enumerate(pixels):
        gc[v, u] = 0.9 - 0.1 * k
        quat[:, v, u] = canonical_quat(matrix_to_quat(R))
        width[v, u] = nu
    return gc, quat, width


def test_mirror_flip_keeps_the_grasp_frame_on_an_asymmetric_scene():
    K = intrinsic_matrix(FX, FX, CX, 15.0)
    depth = tilted_plane(0.8, 0.6)                           # a plane tilted about the camera y-axis
    # the flipped image is the image of the mirrored scene (camera x -> -x): the plane z = a - b X
    c = mirror_column(CX)
    assert c == 46
    flipped = flip_columns(depth, c, 0.0)
    valid = flipped > 0
    assert np.allclose(flipped[valid], tilted_plane(0.8, -0.6)[valid])
    assert not valid[:, :c - (W - 1)].any() and valid[:, c - (W - 1):].all()   # columns without a source: invalid
    # about the image centre it would not be: the mirrored plane's depth differs by centimetres
    assert np.abs(flip_columns(depth, W - 1, 0.0) - tilted_plane(0.8, -0.6)).max() > 0.02

    R = Rotation.from_euler("xyz", [0.5, -0.4, 1.2]).as_matrix()     # no symmetry about any camera axis
    pixels = [(30, 10), (26, 20)]
    gc, quat, width = _maps(depth, pixels, R, 0.6)
    props = proposals_from_maps(gc, quat, width, depth, K, 0.08, 0.29, 3, 10)
    # the flip of training.augment: the sample's labels through CompactImage, the maps through flip_columns
    img = CompactImage(depth_mm=np.zeros((H, W), np.uint16), negative=np.zeros((H, W), bool),
                       succ_uv=np.array(pixels, np.int32), succ_quat=quat[:, [v for _, v in pixels],
                                                                             [u for u, _ in pixels]].T.astype(np.float32),
                       succ_width=np.full(2, 0.6, np.float32), grasp_uv=np.array(pixels, np.int32), cx=CX)
    f_depth, f_img = flip_sample(depth, img)
    t = dense_targets(f_img, (H, W), (0, 0, H, W))
    f_gc = np.where(t["success"], flip_columns(gc, c, 0.0), 0.0)
    f_props = proposals_from_maps(f_gc, t["quat"].astype(np.float64), t["width"].astype(np.float64), f_depth, K,
                                  0.08, 0.29, 3, 10)
    assert len(props) == len(f_props) == 2
    D = np.diag([1.0, -1.0, 1.0])
    for p, q in zip(props, f_props):
        # the grasp proposed on the flipped image is the mirror of the grasp proposed on the original
        assert np.allclose(q.T_cam_grasp[:3, 3], MIRROR_CAMERA @ p.T_cam_grasp[:3, 3], atol=1e-5)
        Rq = q.T_cam_grasp[:3, :3]
        assert np.linalg.det(Rq) == pytest.approx(1.0)
        assert np.allclose(Rq[:, 0], MIRROR_CAMERA @ p.T_cam_grasp[:3, 0], atol=1e-5)   # closing axis mirrored
        assert np.allclose(Rq[:, 2], MIRROR_CAMERA @ p.T_cam_grasp[:3, 2], atol=1e-5)   # approach mirrored
        assert np.allclose(Rq, MIRROR_CAMERA @ p.T_cam_grasp[:3, :3] @ D, atol=1e-5)
        assert q.width_m == pytest.approx(p.width_m)
    # the visible contact lands on the mirrored surface point of the flipped depth
    (u, v), (fu, fv) = pixels[0], f_img.succ_uv[0]
    assert np.allclose(deproject(np.array([fu, fv], float), f_depth[fv, fu], K),
                       MIRROR_CAMERA @ deproject(np.array([u, v], float), depth[v, u], K))
    # flipping twice is the identity (labels and quaternions)
    d2, img2 = flip_sample(f_depth, f_img)
    assert np.array_equal(img2.succ_uv, img.succ_uv)
    assert np.allclose(np.abs(np.sum(img2.succ_quat * img.succ_quat, axis=1)), 1.0, atol=1e-6)
    assert np.allclose(flip_quats(flip_quats(img.succ_quat)), canonical_quat(img.succ_quat), atol=1e-6)


def test_disparity_noise_keeps_invalid_pixels_and_has_the_disparity_spread():
    rng = np.random.default_rng(3)
    depth = np.full((200, 200), 1.0)
    depth[:10] = 0.0
    noisy = disparity_noise(depth, 0.125, 480.0, 0.075, rng)
    assert (noisy[:10] == 0).all() and (noisy[10:] > 0).all()
    # d = F b / disp: sigma_d ~= d² sigma / (F b) = 1 / 36 * 0.125 m at 1 m
    assert np.std(noisy[10:]) == pytest.approx(0.125 / 36.0, rel=0.05)
    assert np.mean(noisy[10:]) == pytest.approx(1.0, abs=1e-3)


def test_training_sample_crops_around_grasps_and_keeps_labels():
    rng = np.random.default_rng(0)
    depth_mm = np.full((120, 160), 900, np.uint16)
    neg = np.ones((120, 160), bool)
    neg[50:70, 60:100] = False
    uv = np.array([[80, 60]], np.int32)
    img = CompactImage(depth_mm=depth_mm, negative=neg, succ_uv=uv,
                       succ_quat=np.array([[1.0, 0.0, 0.0, 0.0]], np.float32),
                       succ_width=np.array([0.5], np.float32), grasp_uv=uv, cx=79.5)
    cfg = AugmentConfig(crop_px=64, flip_probability=0.5, noise_sigma_px=0.0, uniform_crop_probability=0.0)
    for _ in range(20):
        s = training_sample(img, cfg, (0.2, 1.5), rng)
        assert s["input"].shape == (3, 64, 64) and s["input"].dtype == np.uint8
        assert s["success"].sum() == 1                       # the crop always holds the grasp it is centred on
        v, u = np.argwhere(s["success"])[0]
        assert s["width"][v, u] == pytest.approx(0.5) and not s["negative"][v, u]


def test_uniform_crops_reach_the_background_far_from_the_grasps():
    """A share of the crops lies anywhere in the image (the far floor, the borders), the rest about a grasp."""
    from homegrasp.training.augment import crop_window

    img = CompactImage(depth_mm=np.full((480, 640), 900, np.uint16), negative=np.ones((480, 640), bool),
                       succ_uv=np.array([[600, 40]], np.int32), succ_quat=np.array([[1.0, 0, 0, 0]], np.float32),
                       succ_width=np.array([0.5], np.float32), grasp_uv=np.array([[600, 40]], np.int32), cx=319.5)
    rng = np.random.default_rng(0)
    about = [crop_window(img, (480, 640), 128, rng, 0.0) for _ in range(200)]
    assert all(c0 <= 600 < c0 + 128 and r0 <= 40 < r0 + 128 for r0, c0, _, _ in about)
    anywhere = [crop_window(img, (480, 640), 128, rng, 0.25) for _ in range(400)]
    holds = np.array([c0 <= 600 < c0 + 128 and r0 <= 40 < r0 + 128 for r0, c0, _, _ in anywhere])
    assert 0.15 < 1 - holds.mean() < 0.3                   # ~a quarter miss the grasp (a uniform crop rarely holds it)
    assert min(c0 for _, c0, _, _ in anywhere) < 100 and max(r0 for r0, _, _, _ in anywhere) > 300


def test_batchnorm_unet_answers_a_crop_as_the_full_image():
    """Trained on crops, run on full images: with BatchNorm (running statistics at evaluation) a pixel's
    output depends only on its receptive field, so a crop gives the full image's maps inside it; GroupNorm
    takes its statistics over the whole input, so the same pixels answer differently (the floor of a
    tabletop image scored as grasps only in the full image)."""
    torch = pytest.importorskip("torch")
    from homegrasp.training.gpnetplus_model import build_network

    torch.manual_seed(0)
    x = torch.rand(1, 3, 96, 160)
    x[..., 80:] *= 0.2                                     # not stationary: the crop's statistics differ
    diffs = {}
    for norm in ("batch", "group"):
        net = build_network({"kind": "unet", "widths": [8, 8], "norm": norm})
        if norm == "batch":                                # running statistics as after training
            net.train()
            with torch.no_grad():
                net(torch.rand(4, 3, 64, 64))
        net.eval()
        with torch.no_grad():
            full = net(x)[0]
            crop = net(x[..., 16:80, 16:80])[0]            # offset and size multiples of 2^levels
        diffs[norm] = float((crop[:, 16:48, 16:48] - full[:, 32:64, 32:64]).abs().max())
    assert diffs["batch"] < 1e-5 and diffs["group"] > 1e-3, diffs


def test_unet_maps_have_the_input_resolution_and_the_gpnetplus_ranges():
    torch = pytest.importorskip("torch")
    from homegrasp.training.gpnetplus_model import build_network

    net = build_network({"kind": "unet", "widths": [8, 8, 8]})
    x = torch.rand(2, 3, 50, 70)                           # not a multiple of 8: padded inside
    with torch.no_grad():
        gc, q, nu = net(x)
    assert gc.shape == (2, 50, 70) and q.shape == (2, 4, 50, 70) and nu.shape == (2, 50, 70)
    assert float(gc.min()) >= 0 and float(gc.max()) <= 1 and float(nu.min()) >= 0 and float(nu.max()) <= 1
    assert torch.allclose(q.norm(dim=1), torch.ones(2, 50, 70), atol=1e-5)
    with pytest.raises(ValueError, match="unknown GP-net"):
        build_network({"kind": "resnet"})
    old = build_network({"channels": 4, "layers": 1})      # checkpoints of the plain FCN (no kind) still load
    assert old.arch["kind"] == "fcn"
