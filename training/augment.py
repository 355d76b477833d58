"""Training samples of the GP-net+ view: compact images, mirror flips, depth noise and crops (numpy only).

The training loop (``training.gpnetplus_model.train_gpnetplus``) keeps every training image in a
compact form (``CompactImage``: depth in millimetres, the negative mask, the successful grasps
as sparse pixel lists) and draws each step's samples from it with ``training_sample``:

1. **Depth noise** (``disparity_noise``): the structured-light model of the dataset (thesis §4.2,
   SPEC §4) is Gaussian in disparity, d = F·b / disp; a fresh draw disp' = disp + N(0, σ²) per
   sample (σ = ``noise_sigma_px``, default one disparity quantum, 1/8 px at F = 480 px, b = 0.075 m:
   ±3.5 mm at 1 m, ±7.8 mm at 1.5 m) is added to the (already noisy) depth, so an image never
   repeats exactly. Invalid pixels (0) stay invalid.
2. **Mirror flip** (``flip_sample``) with probability ``flip_probability``: the image is mirrored
   about the camera's principal column, u' = c − u with c = round(2·cx) (not about the image
   centre: cx = 331.3 px at 640 px, so a flip about (W − 1)/2 would move every de-projected
   point by 23.6 px·d/fx, 3.8 cm at 1 m). The mirrored image is the view of the mirrored scene
   (camera x → −x). Its grasps are the mirrored grasps: with M = diag(−1, 1, 1) (camera frame)
   the closing axis and the approach become M·x and M·z, and y = z × x becomes −M·y, so
   R' = M · R · diag(1, −1, 1), a proper rotation (the parallel-jaw gripper is symmetric about
   its x-z plane, so the mirrored grasp is the same grasp). The visible contact stays the visible
   contact. Vertical flips are not used: the dataset's images are upright (camera x parallel
   to the floor, §3.2), a vertical flip would put gravity upwards. The columns that have no
   source (u' < c − (W − 1), 24 px at the SPEC intrinsics) become invalid depth without labels.
3. **Crop** of ``crop_px`` × ``crop_px`` pixels at full resolution, centred on a labelled grasp
   pixel (successful or failed, drawn uniformly, jittered by up to ±``crop_px``/4), or anywhere in
   the image with probability ``uniform_crop_probability`` (and always when the image has no grasp):
   the network is fully convolutional, so a crop is a smaller image with the same loss (a sum over
   its pixels, ``training.losses``). The uniform crops matter: crops only about the grasps never
   show the background far from the objects (a tabletop image's floor at other depths, the image
   borders), and a network trained on them alone gave 3.5 % of the far floor pixels (more than
   128 px from an object) a confidence >= 0.29, so the proposer's best peaks lay on the floor
   (gpnet-sim-tabletop, N = 1160, 1000 steps: the median of the top-5 peaks 179 px from any object).

Frames: camera = OpenCV, pixel (u, v) = (column, row); quaternions wxyz R_cam_grasp, w >= 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from homegrasp.schemas.conventions import canonical_quat, matrix_to_quat, quat_to_matrix

from .colormap import depth_to_jet

MIRROR_CAMERA = np.diag([-1.0, 1.0, 1.0])   # camera x -> -x
MIRROR_GRASP = np.diag([1.0, -1.0, 1.0])    # grasp y -> -y keeps the frame right-handed
MM_PER_M = 1000.0


@dataclass(frozen=True)
class AugmentConfig:
    """What ``training_sample`` does to one image (see the module docstring)."""

    crop_px: int = 192
    flip_probability: float = 0.5
    uniform_crop_probability: float = 0.25   # a crop anywhere in the image instead of about a grasp
    noise_sigma_px: float = 0.125
    focal_px: float = 480.0       # the noise model's projector focal length (SPEC §4)
    baseline_m: float = 0.075


@dataclass(frozen=True)
class CompactImage:
    """One training image as the training loop keeps it in memory.

    depth_mm (H, W) uint16 noisy depth in millimetres (0 = invalid); negative (H, W) bool;
    succ_uv (n, 2) int32 pixels (u, v) of successful grasps, succ_quat (n, 4) float32 wxyz,
    succ_width (n,) float32 ν; grasp_uv (m, 2) int32 every labelled grasp pixel (success or
    tested failure: where crops are centred); cx the principal column (px)."""

    depth_mm: np.ndarray
    negative: np.ndarray
    succ_uv: np.ndarray
    succ_quat: np.ndarray
    succ_width: np.ndarray
    grasp_uv: np.ndarray
    cx: float


def compact_image(item: dict) -> CompactImage:
    """A GP-net+ loader item (``GraspDataset(view="gpnetplus")``, with ``K``) -> ``CompactImage``."""
    success = np.asarray(item["success"], dtype=bool)
    v, u = np.nonzero(success)
    fv, fu = np.nonzero(np.asarray(item["negative"], dtype=bool) & _grasp_pixels(item))
    depth = np.asarray(item["depth"], dtype=np.float64)
    return CompactImage(
        depth_mm=np.clip(np.rint(depth * MM_PER_M), 0, np.iinfo(np.uint16).max).astype(np.uint16),
        negative=np.asarray(item["negative"], dtype=bool).copy(),
        succ_uv=np.stack([u, v], 1).astype(np.int32),
        succ_quat=np.asarray(item["quat"], dtype=np.float32)[:, v, u].T.copy(),
        succ_width=np.asarray(item["width"], dtype=np.float32)[v, u].copy(),
        grasp_uv=np.concatenate([np.stack([u, v], 1), np.stack([fu, fv], 1)]).astype(np.int32),
        cx=float(np.asarray(item["K"])[0, 2]))


def _grasp_pixels(item: dict) -> np.ndarray:
    """Pixels that hold a grasp record (the loader writes a unit quaternion there, zeros elsewhere)."""
    return np.any(np.asarray(item["quat"]) != 0, axis=0)


def disparity_noise(depth: np.ndarray, sigma_px: float, focal_px: float, baseline_m: float,
                    rng: np.random.Generator) -> np.ndarray:
    """(H, W) depth (m, 0 = invalid) -> float32 depth with Gaussian disparity noise N(0, sigma_px²) px
    (disp = focal_px · baseline_m / depth); invalid pixels and non-positive disparities give 0."""
    depth = np.asarray(depth, dtype=np.float64)
    valid = depth > 0
    fb = focal_px * baseline_m
    disp = fb / np.where(valid, depth, 1.0) + rng.normal(0.0, sigma_px, size=depth.shape)
    ok = valid & (disp > 0)
    out = np.zeros(depth.shape, dtype=np.float32)
    out[ok] = fb / disp[ok]
    return out


def mirror_column(cx: float) -> int:
    """c of the mirror u' = c - u about the principal column cx (px)."""
    return int(round(2.0 * cx))


def flip_columns(image: np.ndarray, c: int, fill) -> np.ndarray:
    """(..., H, W) -> (..., H, W) with out[..., u'] = image[..., c - u'] where 0 <= c - u' < W, else ``fill``."""
    W = image.shape[-1]
    out = np.full_like(image, fill)
    lo, hi = max(0, c - (W - 1)), min(W - 1, c)     # destination columns with a source
    if lo <= hi:
        out[..., lo:hi + 1] = image[..., c - hi:c - lo + 1][..., ::-1]
    return out


def flip_rotations(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) R_cam_grasp -> the mirrored grasps' rotations M · R · diag(1, -1, 1) (proper)."""
    return MIRROR_CAMERA @ np.asarray(R, dtype=np.float64) @ MIRROR_GRASP


def flip_quats(quat: np.ndarray) -> np.ndarray:
    """(n, 4) wxyz R_cam_grasp -> (n, 4) wxyz of ``flip_rotations`` (w >= 0)."""
    quat = np.asarray(quat, dtype=np.float64).reshape(-1, 4)
    if not len(quat):
        return quat.astype(np.float32)
    return canonical_quat(matrix_to_quat(flip_rotations(quat_to_matrix(quat)))).reshape(-1, 4).astype(np.float32)


def flip_uv(uv: np.ndarray, c: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """(n, 2) pixels -> (mirrored pixels, (n,) bool: the mirrored pixel lies in the image)."""
    uv = np.asarray(uv).copy()
    uv[:, 0] = c - uv[:, 0]
    return uv, (uv[:, 0] >= 0) & (uv[:, 0] < width)


def flip_sample(depth: np.ndarray, img: CompactImage) -> tuple[np.ndarray, CompactImage]:
    """Mirror one image (depth (H, W) m and its labels) about its principal column (module docstring)."""
    c, W = mirror_column(img.cx), depth.shape[1]
    succ_uv, s_in = flip_uv(img.succ_uv, c, W)
    grasp_uv, g_in = flip_uv(img.grasp_uv, c, W)
    flipped = CompactImage(depth_mm=img.depth_mm, negative=flip_columns(img.negative, c, False),
                           succ_uv=succ_uv[s_in], succ_quat=flip_quats(img.succ_quat)[s_in],
                           succ_width=img.succ_width[s_in], grasp_uv=grasp_uv[g_in], cx=img.cx)
    return flip_columns(depth, c, 0.0), flipped


def dense_targets(img: CompactImage, shape: tuple[int, int], window: tuple[int, int, int, int]
                  ) -> dict[str, np.ndarray]:
    """The loader's dense targets (success, negative, quat, width) of ``img`` inside ``window``
    (row0, col0, rows, cols) of an image of ``shape``."""
    r0, c0, h, w = window
    success = np.zeros((h, w), dtype=bool)
    quat = np.zeros((4, h, w), dtype=np.float32)
    width = np.zeros((h, w), dtype=np.float32)
    u, v = img.succ_uv[:, 0] - c0, img.succ_uv[:, 1] - r0
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    success[v[inside], u[inside]] = True
    quat[:, v[inside], u[inside]] = img.succ_quat[inside].T
    width[v[inside], u[inside]] = img.succ_width[inside]
    return {"success": success, "negative": img.negative[r0:r0 + h, c0:c0 + w].copy(), "quat": quat, "width": width}


def crop_window(img: CompactImage, shape: tuple[int, int], crop_px: int, rng: np.random.Generator,
                uniform_probability: float = 0.0) -> tuple[int, int, int, int]:
    """(row0, col0, rows, cols) of a crop centred near a labelled grasp pixel, or with probability
    ``uniform_probability`` (and always without a grasp) anywhere in the image (module docstring)."""
    H, W = shape
    h, w = min(crop_px, H), min(crop_px, W)
    if len(img.grasp_uv) and not (uniform_probability > 0 and rng.random() < uniform_probability):
        u, v = img.grasp_uv[rng.integers(len(img.grasp_uv))]
        j = rng.integers(-(crop_px // 4), crop_px // 4 + 1, size=2)
        cu, cv = int(u) + int(j[0]), int(v) + int(j[1])
    else:
        cu, cv = int(rng.integers(W)), int(rng.integers(H))
    r0 = int(np.clip(cv - h // 2, 0, H - h))
    c0 = int(np.clip(cu - w // 2, 0, W - w))
    return r0, c0, h, w


def training_sample(img: CompactImage, cfg: AugmentConfig, depth_range: tuple[float, float],
                    rng: np.random.Generator) -> dict[str, np.ndarray]:
    """One augmented crop of ``img``: input (3, h, w) uint8 jet and the targets of ``dense_targets``."""
    depth = img.depth_mm.astype(np.float32) / np.float32(MM_PER_M)
    if cfg.noise_sigma_px > 0:
        depth = disparity_noise(depth, cfg.noise_sigma_px, cfg.focal_px, cfg.baseline_m, rng)
    if rng.random() < cfg.flip_probability:
        depth, img = flip_sample(depth, img)
    r0, c0, h, w = window = crop_window(img, depth.shape, cfg.crop_px, rng, cfg.uniform_crop_probability)
    crop = depth[r0:r0 + h, c0:c0 + w]
    return {"input": depth_to_jet(crop, depth_range, channels_first=True), **dense_targets(img, depth.shape, window)}
