"""Structured-light (Kinect-style) depth noise, SPEC §4 steps 1-5, vectorised.

The model the thesis used (§4.2): bilinear sub-pixel jitter, disparity quantised
to 1/8 px, a 9×9 dot-pattern window filter that drops depth where the projected
dots do not agree (surfaces nearly parallel to the ray, depth edges), and a final
disparity-domain Gaussian quantisation. All randomness comes from the generator
passed in; the dot pattern covers the whole image (the reference code's 633 px
pattern left the right-hand columns always invalid).

Random draws, in order: dot pattern (H, W) uniforms, jitter (2, H, W) normals,
final noise (H, W) normals.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

from homegrasp.schemas.config.scenes import NoiseConfig
from homegrasp.schemas.tolerances import FULL_WEIGHT_SLACK


def dot_pattern(shape: tuple[int, int], fraction: float, rng: np.random.Generator) -> np.ndarray:
    """Seeded pseudo-random projector pattern: (H, W) bool, True at ~``fraction`` of pixels."""
    return rng.random(shape) < fraction


@lru_cache(maxsize=4)
def _pixel_grid(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """(v, u) pixel coordinates of an (h, w) image, (h, w) float64 each, read-only (shared)."""
    vv, uu = np.mgrid[0:h, 0:w].astype(np.float64)
    vv.flags.writeable = False
    uu.flags.writeable = False
    return vv, uu


def remap_maps(shape: tuple[int, int], shifts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The sample positions of ``remap_bilinear``: pixel (u, v) + (2, H, W) ``shifts`` (px),
    clamped to the image; (map_u, map_v), (H, W) float32 each."""
    h, w = shape
    vv, uu = _pixel_grid(h, w)
    out = []
    for grid, shift, hi in ((uu, shifts[0], w - 1), (vv, shifts[1], h - 1)):
        pos = np.add(grid, shift)
        np.clip(pos, 0.0, hi, out=pos)
        out.append(pos.astype(np.float32))
    return out[0], out[1]


def remap_bilinear(image: np.ndarray, shifts: np.ndarray,
                   maps: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Step 1: resample an (H, W) image bilinearly at pixel positions shifted by (2, H, W)
    offsets (px; shifts[0] along u, shifts[1] along v), clamped to the image. float32 out.
    ``maps``: ``remap_maps(image.shape, shifts)`` when the caller already has them."""
    map_u, map_v = remap_maps(image.shape, shifts) if maps is None else maps
    return cv2.remap(image.astype(np.float32), map_u, map_v, interpolation=cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)


def quantise(x: np.ndarray, quantum: float) -> np.ndarray:
    return np.round(x / quantum) * quantum


def _window_offsets(window: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Row/column offsets of a window×window neighbourhood and their squared radii, row-major."""
    c = window // 2
    dr, dc = np.mgrid[-c:window - c, -c:window - c]
    return dr.ravel(), dc.ravel(), (dr**2 + dc**2).ravel().astype(np.float64)


def _window_sum(image: np.ndarray, k: int) -> np.ndarray:
    """Sum over the k×k window centred on each pixel, zero outside the image. (H, W) float64."""
    return cv2.boxFilter(image, cv2.CV_64F, (k, k), normalize=False, borderType=cv2.BORDER_CONSTANT)


def _window_count(mask: np.ndarray, k: int) -> np.ndarray:
    """``_window_sum`` of an (H, W) bool mask, from an integer summed-area table: the counts are
    small integers, exact in either sum, so the result equals ``_window_sum(mask.astype(float))``."""
    c = k // 2
    h, w = mask.shape
    table = cv2.integral(np.pad(mask.view(np.uint8), c), sdepth=cv2.CV_32S)
    counts = table[k:k + h, k:k + w] - table[:h, k:k + w] - table[k:k + h, :w] + table[:h, :w]
    return counts.astype(np.float64)


def filter_disparity(disp: np.ndarray, valid: np.ndarray, dots: np.ndarray, cfg: NoiseConfig) -> np.ndarray:
    """Step 3: the dot-pattern window filter.

    disp:  (H, W) float64 disparity (px), meaningful where ``valid``.
    valid: (H, W) bool, a surface was seen at that pixel.
    dots:  (H, W) bool projector pattern.
    Returns (H, W) float64 disparity, NaN where invalid.

    A dot centre c is accepted if more than n_dots/divisor of the window's dots are
    valid, and still more than that many remain after discarding dots whose
    deviation from the window's mean valid disparity, weighted by 1/(1.44·r²)
    (1 at r = 0), is ≥ threshold. An accepted centre writes its disparity to the
    pixels within r² ≤ fill_radius_sq; a pixel reached by several centres keeps the
    one with the largest 1/(1 + r²) (ties: the first centre in row-major order, as
    the reference's sequential scan did). Windows at the border see no dots and no
    valid pixels outside the image, so every column and row can be accepted.
    """
    h, w = disp.shape
    k = int(cfg.window)
    c = k // 2
    dv = dots & valid
    n_dots = _window_count(dots, k)
    n_valid_dots = _window_count(dv, k)
    n_valid = _window_count(valid, k)
    disp_v = np.where(valid, disp, 0.0)
    mean = _window_sum(disp_v, k) / np.maximum(n_valid, 1.0)
    need = n_dots / cfg.valid_dot_divisor
    cand = dots & valid & (n_valid_dots > need)
    rows, cols = np.nonzero(cand)

    # Second test, only at candidate centres: for each window offset find the candidates whose
    # neighbour there is a valid dot (about one in nine), and test only those (flat indices
    # into the zero-padded images; a candidate meets each offset once, so the counts add up).
    wp = w + 2 * c
    pad_disp = np.pad(disp_v, c).ravel()
    pad_dv = np.pad(dv, c).ravel()
    dr, dc, r2 = _window_offsets(k)
    weight = 1.0 / np.where(r2 == 0, 1.0, 1.44 * r2)
    centre = (rows + c) * wp + (cols + c)
    m = mean[rows, cols]
    inliers = np.zeros(len(rows), dtype=np.int32)
    nb = np.empty_like(centre)
    for o in range(len(dr)):
        np.add(centre, dr[o] * wp + dc[o], out=nb)
        at = np.flatnonzero(np.take(pad_dv, nb))
        inliers[at[np.abs(np.take(pad_disp, nb[at]) - m[at]) * weight[o] < cfg.deviation_threshold]] += 1
    acc = inliers > need[rows, cols]
    centre = centre[acc]
    value = quantise(disp_v[rows[acc], cols[acc]], cfg.disparity_quantum_px)

    # Fill: a pixel keeps the accepted centre with the largest 1/(1+r²); ties go to the
    # centre first in row-major order. Writing offsets from the lowest priority to the
    # highest lets the last write win (one offset never writes a pixel twice).
    order = np.lexsort((dc, dr, r2))  # priority: r2 ascending, then the centre p + (dr, dc) row-major
    out = np.full((h + 2 * c) * wp, np.nan)
    for o in order[::-1]:
        if r2[o] > cfg.fill_radius_sq:
            continue
        # the pixel p reached from centre q is q - (dr, dc) for the offset (dr, dc) of q from p
        out[centre - (dr[o] * wp + dc[o])] = value
    return out.reshape(h + 2 * c, wp)[c:c + h, c:c + w]


def final_quantisation(depth: np.ndarray, cfg: NoiseConfig, rng: np.random.Generator) -> np.ndarray:
    """Step 5: z = round(100·depth) cm; noisy = C / round(C / z + N(0,1)·σ + 0.5) / 100 m; 0 stays 0."""
    noise = rng.normal(0.0, 1.0, size=depth.shape)
    z_cm = np.round(100.0 * depth)
    ok = z_cm > 0
    out = np.zeros(depth.shape, dtype=np.float64)
    denom = np.round(cfg.final_constant / np.where(ok, z_cm, 1.0) + noise * cfg.final_sigma + 0.5)
    ok &= denom > 0
    out[ok] = cfg.final_constant / denom[ok] / 100.0
    return out


def kinect_noise(depth: np.ndarray, cfg: NoiseConfig, rng: np.random.Generator) -> np.ndarray:
    """Noisy depth of a clean (H, W) depth image (m along the optical axis, 0 = no surface).

    Returns (H, W) float32 metres, 0 = invalid. Steps 1-5 of SPEC §4; with
    ``cfg.enabled`` False the clean depth is returned unchanged (as float32).
    """
    depth = np.asarray(depth, dtype=np.float32)
    if not cfg.enabled:
        return depth.copy()
    dots = dot_pattern(depth.shape, cfg.dot_fraction, rng)
    h, w = depth.shape
    shifts = rng.normal(0.0, cfg.jitter_sigma_px, size=(2, h, w))
    maps = remap_maps(depth.shape, shifts)  # one set of sample positions for both resamplings
    jittered = remap_bilinear(depth, shifts, maps).astype(np.float64)
    # A sample that mixes in "no surface" (0) is not a depth: treat it as invalid rather
    # than as a phantom surface halfway to the camera.
    valid = remap_bilinear((depth > 0).astype(np.float32), shifts, maps) >= 1.0 - FULL_WEIGHT_SLACK
    fb = cfg.focal_px * cfg.baseline_m
    disp = quantise(fb / np.where(valid, jittered, 1.0), cfg.disparity_quantum_px)
    valid &= disp > 0.0
    filtered = filter_disparity(disp, valid, dots, cfg)
    ok = np.isfinite(filtered) & (filtered > 0)
    depth_f = np.zeros(depth.shape)
    depth_f[ok] = fb / filtered[ok]
    return final_quantisation(depth_f, cfg, rng).astype(np.float32)
