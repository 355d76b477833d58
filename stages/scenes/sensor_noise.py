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

from dataclasses import dataclass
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


def remap_maps(shape: tuple[int, int], shifts: np.ndarray,
               overwrite_shifts: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The sample positions of ``remap_bilinear``: pixel (u, v) + (2, H, W) ``shifts`` (px),
    clamped to the image; (map_u, map_v), (H, W) float32 each. ``overwrite_shifts``: the float64
    positions are computed in ``shifts`` itself (the caller has no further use for it)."""
    h, w = shape
    vv, uu = _pixel_grid(h, w)
    out = []
    for grid, shift, hi in ((uu, shifts[0], w - 1), (vv, shifts[1], h - 1)):
        pos = np.add(grid, shift, out=shift if overwrite_shifts else None)
        np.clip(pos, 0.0, hi, out=pos)
        out.append(pos.astype(np.float32))
    return out[0], out[1]


def remap_bilinear(image: np.ndarray, shifts: np.ndarray,
                   maps: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Step 1: resample an (H, W) image bilinearly at pixel positions shifted by (2, H, W)
    offsets (px; shifts[0] along u, shifts[1] along v), clamped to the image. float32 out.
    ``maps``: ``remap_maps(image.shape, shifts)`` when the caller already has them."""
    map_u, map_v = remap_maps(image.shape, shifts) if maps is None else maps
    return cv2.remap(image.astype(np.float32, copy=False), map_u, map_v, interpolation=cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)


def quantise(x: np.ndarray, quantum: float) -> np.ndarray:
    """``round(x / quantum) * quantum``, elementwise (a new array)."""
    return np.round(x / quantum) * quantum


def _quantise_in_place(x: np.ndarray, quantum: float) -> np.ndarray:
    """``quantise`` into ``x`` itself (float64; the same operations, so the same numbers)."""
    np.divide(x, quantum, out=x)
    np.round(x, out=x)
    np.multiply(x, quantum, out=x)
    return x


def _window_offsets(window: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Row/column offsets of a window×window neighbourhood and their squared radii, row-major."""
    c = window // 2
    dr, dc = np.mgrid[-c:window - c, -c:window - c]
    return dr.ravel(), dc.ravel(), (dr**2 + dc**2).ravel().astype(np.float64)


def _window_sum(image: np.ndarray, k: int) -> np.ndarray:
    """Sum over the k×k window centred on each pixel, zero outside the image. (H, W) float64."""
    return cv2.boxFilter(image, cv2.CV_64F, (k, k), normalize=False, borderType=cv2.BORDER_CONSTANT)


def _window_count(mask: np.ndarray, k: int) -> np.ndarray:
    """The number of True pixels of an (H, W) bool mask in the k×k window centred on each pixel
    (none outside the image): ``_window_sum(mask.astype(float))`` as integers, (H, W) uint8
    (int32 for windows over 255 pixels). The box filter sums integers exactly."""
    depth = cv2.CV_8U if k * k <= 255 else cv2.CV_32S
    return cv2.boxFilter(mask.view(np.uint8), depth, (k, k), normalize=False, borderType=cv2.BORDER_CONSTANT)


@dataclass(frozen=True)
class AcceptedDots:
    """The dot centres step 3 accepts, in row-major order, in the frame of the image zero-padded
    by ``pad`` = window // 2 pixels on every side (so that every window offset of a centre is a
    valid flat index): ``centre`` (n,) int64 flat indices into the (H + 2·pad, W + 2·pad) padded
    image, ``value`` (n,) float64 their quantised disparities (px)."""

    centre: np.ndarray
    value: np.ndarray
    shape: tuple[int, int]
    pad: int


def accepted_dots(disp: np.ndarray, valid: np.ndarray, dots: np.ndarray, cfg: NoiseConfig) -> AcceptedDots:
    """Step 3's test: the dot centres ``filter_disparity`` accepts (arguments as there)."""
    h, w = disp.shape
    k = int(cfg.window)
    c = k // 2
    hp, wp = h + 2 * c, w + 2 * c
    dv = dots & valid
    # The disparity of the valid pixels (0 elsewhere), zero-padded; disp_v is its interior.
    pad_disp = np.zeros((hp, wp))
    disp_v = pad_disp[c:c + h, c:c + w]
    np.copyto(disp_v, disp, where=valid)
    pad_dv = np.zeros((hp, wp), dtype=bool)
    pad_dv[c:c + h, c:c + w] = dv
    pad_disp = pad_disp.ravel()
    pad_dv = pad_dv.ravel()

    # First test, at the valid dots only: more than n_dots / divisor of the window's dots valid.
    flat = np.flatnonzero(dv)
    n_dots = _window_count(dots, k).ravel()[flat]
    need = n_dots / cfg.valid_dot_divisor
    keep = _window_count(dv, k).ravel()[flat] > need
    flat, need = flat[keep], need[keep]
    rows = flat // w
    centre = flat + (2 * c) * rows + (c * wp + c)
    # The mean valid disparity of each candidate's window.
    n_valid = _window_count(valid, k).ravel()[flat].astype(np.float64)
    m = _window_sum(disp_v, k).ravel()[flat] / np.maximum(n_valid, 1.0)

    # Second test, only at candidate centres: for each window offset find the candidates whose
    # neighbour there is a valid dot (about one in nine), and test only those (flat indices
    # into the zero-padded images; a candidate meets each offset once, so the counts add up).
    # The neighbour at offset (dr, dc) of the window whose first pixel is ``first`` is
    # first + (dr + c)·wp + (dc + c): read it through a view starting there.
    dr, dc, r2 = _window_offsets(k)
    weight = 1.0 / np.where(r2 == 0, 1.0, 1.44 * r2)
    inliers = np.zeros(len(flat), dtype=np.int32)
    first = centre - (c * wp + c)
    for o in range(len(dr)):
        s = (dr[o] + c) * wp + (dc[o] + c)
        at = np.flatnonzero(np.take(pad_dv[s:], first))
        inliers[at[np.abs(np.take(pad_disp[s:], first[at]) - m[at]) * weight[o] < cfg.deviation_threshold]] += 1
    centre = centre[inliers > need]
    return AcceptedDots(centre=centre, value=quantise(np.take(pad_disp, centre), cfg.disparity_quantum_px),
                        shape=(h, w), pad=c)


def fill_from_dots(acc: AcceptedDots, values: np.ndarray, background: float, cfg: NoiseConfig) -> np.ndarray:
    """Step 3's fill: (H, W) float64 image of ``values`` (one per accepted centre of ``acc``),
    each written to the pixels within r² ≤ fill_radius_sq of its centre, ``background`` where
    no centre reaches. A view of a padded array."""
    h, w = acc.shape
    c = acc.pad
    wp = w + 2 * c
    dr, dc, r2 = _window_offsets(2 * c + 1)
    # Fill: a pixel keeps the accepted centre with the largest 1/(1+r²); ties go to the
    # centre first in row-major order. Writing offsets from the lowest priority to the
    # highest lets the last write win (one offset never writes a pixel twice).
    order = np.lexsort((dc, dr, r2))  # priority: r2 ascending, then the centre p + (dr, dc) row-major
    out = np.zeros((h + 2 * c) * wp) if background == 0.0 else np.full((h + 2 * c) * wp, background)
    # The pixel p reached from centre q is q - (dr, dc) for the offset (dr, dc) of q from p, i.e.
    # first + (c - dr)·wp + (c - dc) with ``first`` = q - (c, c): written through a view starting there.
    first = acc.centre - (c * wp + c)
    for o in order[::-1]:
        if r2[o] > cfg.fill_radius_sq:
            continue
        out[(c - dr[o]) * wp + (c - dc[o]):][first] = values
    return out.reshape(h + 2 * c, wp)[c:c + h, c:c + w]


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
    acc = accepted_dots(disp, valid, dots, cfg)
    return fill_from_dots(acc, acc.value, np.nan, cfg)


def final_quantisation(depth: np.ndarray, cfg: NoiseConfig, rng: np.random.Generator) -> np.ndarray:
    """Step 5: z = round(100·depth) cm; noisy = C / round(C / z + N(0,1)·σ + 0.5) / 100 m; 0 stays 0.
    (H, W) float64 depth (m, 0 = invalid) in and out."""
    noise = rng.standard_normal(size=depth.shape)  # the numbers of rng.normal(0, 1): loc + scale · z
    z_cm = np.multiply(100.0, depth)
    np.round(z_cm, out=z_cm)
    ok = z_cm > 0
    # In place, the operations of C / where(ok, z, 1) + noise·σ + 0.5, rounded (z_cm holds whole
    # centimetres, so where(ok, z, 1) = fmax(z, 1), NaN included).
    denom = np.fmax(z_cm, 1.0, out=z_cm)
    np.divide(cfg.final_constant, denom, out=denom)
    denom += np.multiply(noise, cfg.final_sigma, out=noise)
    denom += 0.5
    np.round(denom, out=denom)
    ok &= denom > 0
    # C / denom / 100 at every pixel, then 0 where not ok: the same numbers as dividing at the
    # ok pixels only. Where ok, denom is a whole number >= 1, so fmax(denom, 1) leaves it and
    # makes every other quotient finite and positive (NaN included), which times 0 (not ok) is +0.0.
    np.fmax(denom, 1.0, out=denom)
    np.divide(cfg.final_constant, denom, out=denom)
    denom /= 100.0
    out = np.multiply(denom, ok, out=denom)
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
    # rng.normal(0, σ) draws z and returns 0 + σ·z: the same draws, scaled in place (+0.0 vs -0.0
    # of a zero draw aside, which adding the pixel grid removes).
    shifts = rng.standard_normal(size=(2, h, w))
    shifts *= cfg.jitter_sigma_px
    # One set of sample positions for both resamplings (shifts is not needed after them).
    maps = remap_maps(depth.shape, shifts, overwrite_shifts=True)
    jittered = remap_bilinear(depth, shifts, maps).astype(np.float64)
    # A sample that mixes in "no surface" (0) is not a depth: treat it as invalid rather
    # than as a phantom surface halfway to the camera.
    valid = remap_bilinear((depth > 0).astype(np.float32), shifts, maps) >= 1.0 - FULL_WEIGHT_SLACK
    fb = cfg.focal_px * cfg.baseline_m
    # disp = quantise(fb / where(valid, jittered, 1), quantum), in place in jittered.
    np.copyto(jittered, 1.0, where=~valid)
    disp = _quantise_in_place(np.divide(fb, jittered, out=jittered), cfg.disparity_quantum_px)
    valid &= disp > 0.0
    acc = accepted_dots(disp, valid, dots, cfg)
    # Depth fb / disparity of each accepted centre with a positive disparity (all of them: valid
    # disparities are), filled over 0 = invalid.
    depth_at = np.zeros_like(acc.value)
    np.divide(fb, acc.value, out=depth_at, where=acc.value > 0)
    depth_f = fill_from_dots(acc, depth_at, 0.0, cfg)
    return final_quantisation(depth_f, cfg, rng).astype(np.float32)
