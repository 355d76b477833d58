"""The Kinect disparity noise model (SPEC §4 steps 1-5): statistics and determinism."""

from __future__ import annotations

import numpy as np
import pytest

from homegrasp.schemas.config.scenes import NoiseConfig
from homegrasp.stages.scenes.sensor_noise import (
    _window_count,
    _window_sum,
    dot_pattern,
    filter_disparity,
    final_quantisation,
    kinect_noise,
)

H, W = 120, 160


@pytest.fixture(scope="module")
def cfg() -> NoiseConfig:
    return NoiseConfig()


def test_fronto_parallel_plane_stays_valid_and_quantised(cfg):
    depth = np.full((H, W), 1.0, dtype=np.float32)
    noisy = kinect_noise(depth, cfg, np.random.default_rng(0))
    assert noisy.dtype == np.float32 and noisy.shape == (H, W)
    valid = noisy > 0
    assert valid.mean() > 0.9
    # Final quantisation: noisy = 351.3 / k for an integer k (35130 / round(...) / 100).
    k = 351.3 / noisy[valid].astype(np.float64)
    assert np.allclose(k, np.round(k), atol=1e-3)
    assert np.abs(noisy[valid] - 1.0).max() < 0.03
    # The dot pattern covers the full width: the right-hand columns are as valid as the rest.
    assert valid[:, -8:].mean() > 0.85 and valid[:, :8].mean() > 0.85


def _plane_depth(incidence_deg: float) -> np.ndarray:
    """Depth (H, W) of a plane through (0, 0, 1 m) whose normal makes ``incidence_deg`` with the
    optical axis, seen with the tiny preset's intrinsics; 0 outside [0.3, 3] m."""
    f, cx, cy = 155.1, 82.8, 58.8
    vv, uu = np.mgrid[0:H, 0:W]
    rays = np.stack([(uu - cx) / f, (vv - cy) / f, np.ones((H, W))], axis=-1)
    t = np.radians(incidence_deg)
    n = np.array([np.sin(t), 0.0, -np.cos(t)])
    z = (n @ np.array([0.0, 0.0, 1.0])) / (rays @ n)
    return np.where((z > 0.3) & (z < 3.0), z, 0.0).astype(np.float32)


def test_grazing_surface_and_holes_lose_depth(cfg):
    rng = np.random.default_rng(1)
    valid_at = {}
    for angle in (0.0, 45.0, 80.0):
        depth = _plane_depth(angle)
        valid_at[angle] = (kinect_noise(depth, cfg, rng)[depth > 0] > 0).mean()
    assert valid_at[0.0] > 0.9 and valid_at[45.0] > 0.8
    assert valid_at[80.0] < 0.05  # nearly parallel to the rays: depth is lost (thesis §4.2)
    holey = np.full((H, W), 1.2, dtype=np.float32)
    holey[:, 60:100] = 0.0
    noisy = kinect_noise(holey, cfg, rng)
    # No phantom depth inside the hole (accepted dots may fill up to 3 px into it, r² ≤ 9).
    assert np.all(noisy[:, 63:97] == 0.0)
    assert (noisy[:, :50] > 0).mean() > 0.85


def test_noise_is_seeded(cfg):
    depth = np.random.default_rng(5).uniform(0.5, 2.0, (H, W)).astype(np.float32)
    depth = np.repeat(np.repeat(depth[::8, ::8], 8, 0), 8, 1)[:H, :W].copy()  # piecewise planar patches
    a = kinect_noise(depth, cfg, np.random.default_rng(7))
    b = kinect_noise(depth, cfg, np.random.default_rng(7))
    c = kinect_noise(depth, cfg, np.random.default_rng(8))
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert not np.array_equal(a, depth)


def test_window_filter_matches_a_direct_implementation(cfg):
    """The vectorised filter equals a per-window loop written straight from SPEC step 3."""
    rng = np.random.default_rng(3)
    h, w = 30, 34
    disp = np.round(rng.uniform(30, 31, (h, w)) * 8) / 8
    disp[:, :5] += 3.0  # a depth edge
    valid = rng.random((h, w)) > 0.05
    dots = dot_pattern((h, w), cfg.dot_fraction, rng)
    got = filter_disparity(disp, valid, dots, cfg)

    c = cfg.window // 2
    expected = np.full((h, w), np.nan)
    best = np.zeros((h, w))
    for r in range(h):
        for q in range(w):
            if not (dots[r, q] and valid[r, q]):
                continue
            rr, qq = np.mgrid[r - c:r + c + 1, q - c:q + c + 1]
            inside = (rr >= 0) & (rr < h) & (qq >= 0) & (qq < w)
            rr_c, qq_c = np.clip(rr, 0, h - 1), np.clip(qq, 0, w - 1)
            wdots = dots[rr_c, qq_c] & inside
            wvalid = valid[rr_c, qq_c] & inside
            n_dots = wdots.sum()
            if not (wdots & wvalid).sum() > n_dots / cfg.valid_dot_divisor:
                continue
            mean = disp[rr_c, qq_c][wvalid].mean()
            r2 = (rr - r) ** 2 + (qq - q) ** 2
            weight = 1.0 / np.where(r2 == 0, 1.0, 1.44 * r2)
            inl = wdots & wvalid & (np.abs(disp[rr_c, qq_c] - mean) * weight < cfg.deviation_threshold)
            if not inl.sum() > n_dots / cfg.valid_dot_divisor:
                continue
            fill_w = 1.0 / (1.0 + r2)
            write = inside & (r2 <= cfg.fill_radius_sq) & (fill_w > best[rr_c, qq_c])
            best[rr_c[write], qq_c[write]] = fill_w[write]
            expected[rr_c[write], qq_c[write]] = np.round(disp[r, q] * 8) / 8
    assert np.array_equal(np.isnan(got), np.isnan(expected))
    assert np.allclose(got[~np.isnan(got)], expected[~np.isnan(expected)])


def test_window_counts_from_the_summed_area_table_equal_the_box_filter_sums():
    rng = np.random.default_rng(11)
    for shape, k in (((30, 34), 9), ((17, 5), 9), ((40, 41), 5)):
        mask = rng.random(shape) < 0.3
        np.testing.assert_array_equal(_window_count(mask, k), _window_sum(mask.astype(np.float64), k))


def test_final_quantisation_equals_the_masked_formula_bit_for_bit(cfg):
    """The in-place step 5 gives the numbers of SPEC's formula evaluated at the valid pixels only,
    also for depths it never gets from the filter (NaN, inf, negative, below 5 mm)."""
    rng = np.random.default_rng(12)
    depth = rng.uniform(0.0, 12.0, (H, W))
    depth[rng.random(depth.shape) < 0.2] = 0.0
    depth[0, :5] = [np.nan, np.inf, -1.0, 1e-9, 0.004]
    noise = np.random.default_rng(3).normal(0.0, 1.0, size=depth.shape)
    with np.errstate(invalid="ignore"):
        z = np.round(100.0 * depth)
        ok = z > 0
        denom = np.round(cfg.final_constant / np.where(ok, z, 1.0) + noise * cfg.final_sigma + 0.5)
        ok &= denom > 0
        expected = np.zeros(depth.shape)
        expected[ok] = cfg.final_constant / denom[ok] / 100.0
        got = final_quantisation(depth, cfg, np.random.default_rng(3))
    assert got.tobytes() == expected.tobytes()
