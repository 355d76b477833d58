"""The jet colour map of the GP-net+ input (thesis §5.3), in numpy only.

It is matplotlib's ``jet`` (a ``LinearSegmentedColormap`` with 256 entries) rebuilt
from its segment data, so the training package needs no matplotlib or OpenCV.
``tests/test_training_loader.py`` checks it byte for byte against
``matplotlib.colormaps["jet"](x, bytes=True)``. (OpenCV's ``COLORMAP_JET`` is a
different table; do not mix them between training and deployment.)
"""

from __future__ import annotations

import numpy as np

# matplotlib._cm._jet_data: (x, y) breakpoints per channel (y0 == y1 everywhere).
_JET = {
    "red": ((0.0, 0.0), (0.35, 0.0), (0.66, 1.0), (0.89, 1.0), (1.0, 0.5)),
    "green": ((0.0, 0.0), (0.125, 0.0), (0.375, 1.0), (0.64, 1.0), (0.91, 0.0), (1.0, 0.0)),
    "blue": ((0.0, 0.5), (0.11, 1.0), (0.34, 1.0), (0.65, 0.0), (1.0, 0.0)),
}
N_COLOURS = 256


def _lut() -> np.ndarray:
    x = np.linspace(0.0, 1.0, N_COLOURS)
    chans = [np.interp(x, *np.array(_JET[c]).T) for c in ("red", "green", "blue")]
    return (np.clip(np.stack(chans, 1), 0.0, 1.0) * 255).astype(np.uint8)


JET_LUT: np.ndarray = _lut()  # (256, 3) uint8 RGB
_LUT_CHW = np.ascontiguousarray(JET_LUT.T)  # (3, 256): one gather along axis 1 gives (3, H, W)


def normalise_depth(depth: np.ndarray, depth_range: tuple[float, float]) -> np.ndarray:
    """(H, W) depth in metres -> (H, W) float32 in [0, 1] over ``depth_range``, in float32 arithmetic.

    Clipped: nearer than the range -> 0, farther -> 1; 0 m (invalid) -> 0 (dark blue).
    """
    lo, hi = np.float32(depth_range[0]), np.float32(depth_range[1])
    level = (np.asarray(depth, dtype=np.float32) - lo) / (hi - lo)
    return np.clip(level, np.float32(0.0), np.float32(1.0), out=level)


def jet_index(level: np.ndarray) -> np.ndarray:
    """(...) float levels in [0, 1] -> (...) colour-table index, as matplotlib: int(level * 256), 256 -> 255.

    The product is taken in the input's float precision (matplotlib does the same)."""
    level = np.asarray(level)
    if level.dtype.kind != "f":
        level = level.astype(np.float64)
    scaled = level * level.dtype.type(N_COLOURS)
    # uint8 indices: a quarter of the memory traffic of intp, same table entries
    return np.clip(scaled, 0, N_COLOURS - 1, out=scaled).astype(np.uint8)


def jet(level: np.ndarray) -> np.ndarray:
    """(...) float levels in [0, 1] -> (..., 3) uint8 RGB, exactly ``matplotlib.colormaps["jet"](level, bytes=True)``."""
    return JET_LUT[jet_index(level)]


def jet_chw(level: np.ndarray) -> np.ndarray:
    """(H, W) levels -> (3, H, W) uint8 RGB, channel-first (network layout; per-channel gathers are fast)."""
    return np.take(_LUT_CHW, jet_index(level), axis=1)


def depth_to_jet(depth: np.ndarray, depth_range: tuple[float, float] = (0.2, 1.5),
                 channels_first: bool = False) -> np.ndarray:
    """(H, W) depth (m) -> (H, W, 3) (or (3, H, W)) uint8 RGB jet; near = blue, far = red, invalid (0) = dark blue."""
    level = normalise_depth(depth, depth_range)
    return jet_chw(level) if channels_first else jet(level)
