"""Robot-head camera: pose from an origin and a look-to point, pinhole projection,
depth + segmentation rendering (the world's ``camera_image``), and view acceptance (Alg. 5.1 l. 15-27).

Camera frame: OpenCV (x right, y down, z forward along the principal ray); the
x-axis is kept parallel to the floor so images are upright. Pixel (u, v) =
(column, row) with integer values at pixel centres. Depth is metric, measured
along the optical axis (camera z), 0 where no surface was hit.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from homegrasp.schemas.config.scenes import RenderConfig
from homegrasp.schemas.conventions import DegenerateView, intrinsic_matrix, invert_transform, look_at
from homegrasp.schemas.outcomes import SEG_EMPTY, SEG_FIRST_OBJECT
from homegrasp.schemas.tolerances import FAR_PLANE_SLACK, IN_FRONT_M
from homegrasp.stages.sim.physics import PhysicsWorld

# OpenCV camera axes expressed in OpenGL camera axes (x right, y up, z backward).
_T_GL_CV = np.diag([1.0, -1.0, -1.0, 1.0])


def intrinsics(cfg: RenderConfig) -> np.ndarray:
    """(3, 3) float64 pinhole matrix K of the configured camera (px)."""
    return intrinsic_matrix(cfg.fx, cfg.fy, cfg.cx, cfg.cy)


# Where each renderer samples pixel (row i, column j), in GL window coordinates
# (x right, y up from the bottom edge): OpenGL/EGL at the pixel centre
# (j + 0.5, H - i - 0.5); TinyRenderer at the integer corner (j, H - 1 - i).
# Expressed as the offsets (ox, oy) that make column j / row i see u = j, v = i.
PIXEL_OFFSETS = {"egl": (0.5, 0.5), "tiny": (0.0, 1.0)}


def projection_matrix_gl(K: np.ndarray, width: int, height: int, near: float, far: float,
                         renderer: str = "egl") -> np.ndarray:
    """(4, 4) OpenGL projection reproducing K exactly for ``renderer``'s pixel sampling,
    so that the rendered pixel (row v, column u) shows the ray through (u, v) of K."""
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    ox, oy = PIXEL_OFFSETS[renderer]
    P = np.zeros((4, 4))
    P[0, 0] = 2.0 * fx / width
    P[0, 2] = 1.0 - 2.0 * (cx + ox) / width
    P[1, 1] = 2.0 * fy / height
    P[1, 2] = 2.0 * (cy + oy) / height - 1.0
    P[2, 2] = -(far + near) / (far - near)
    P[2, 3] = -2.0 * far * near / (far - near)
    P[3, 2] = -1.0
    return P


def render(world: PhysicsWorld, T_world_cam: np.ndarray, cfg: RenderConfig,
           segment_of_body: dict[int, int], roi: tuple[int, int, int, int] | None = None
           ) -> tuple[np.ndarray, np.ndarray]:
    """Render depth and segmentation from camera pose T_world_cam (4, 4).

    segment_of_body maps pybullet body ids to our segment values (schemas.outcomes:
    1 floor, 2 furniture, 3 + i instance i); unknown bodies and empty pixels get 0.
    Returns depth (H, W) float32 m along the optical axis (0 = nothing within far) and
    segmentation (H, W) uint16.

    roi: optional pixel window (u0, v0, u1, v1) (columns u0..u1-1, rows v0..v1-1): only
    that part of the image is rendered, with the same camera (the principal point shifted
    by (u0, v0)); the arrays are then (v1 - v0, u1 - u0).
    """
    K = intrinsics(cfg)
    width, height = cfg.width, cfg.height
    if roi is not None:
        u0, v0, u1, v1 = (int(x) for x in roi)
        K = K.copy()
        K[0, 2] -= u0
        K[1, 2] -= v0
        width, height = u1 - u0, v1 - v0
    P = projection_matrix_gl(K, width, height, cfg.near_m, cfg.far_m, world.renderer_in_use)
    zbuf, seg = world.camera_image(invert_transform(T_world_cam @ _T_GL_CV), P, width, height)
    n, f = cfg.near_m, cfg.far_m
    empty = (seg < 0) | (zbuf >= 1.0 - FAR_PLANE_SLACK)
    # The GL depth buffer stores non-linear window depth in [0, 1]; invert the projection:
    # depth = f·n / (f - (f - n)·zbuf), computed in place in the buffer (a fresh array).
    depth = np.multiply(f - n, zbuf, out=zbuf)
    np.subtract(f, depth, out=depth)
    np.divide(f * n, depth, out=depth)
    np.putmask(depth, empty, 0.0)
    return depth.astype(np.float32), segment_values(seg, empty, segment_of_body)


def segment_values(body_ids: np.ndarray, empty: np.ndarray, segment_of_body: dict[int, int]) -> np.ndarray:
    """(H, W) uint16 segment values of (H, W) int64 pybullet body ids: ``segment_of_body`` of the
    id, SEG_EMPTY where ``empty`` ((H, W) bool) or the body is not in the map. One table lookup
    per pixel (body ids are small non-negative integers: slot 0 is "negative", the last slot
    "beyond the largest mapped id")."""
    if not segment_of_body:
        return np.full(body_ids.shape, SEG_EMPTY, dtype=np.uint16)
    keys = np.array(sorted(segment_of_body), dtype=np.int64)
    if keys[0] < 0:
        raise ValueError(f"pybullet body ids are >= 0, got {int(keys[0])}")
    table = np.full(int(keys[-1]) + 3, SEG_EMPTY, dtype=np.uint16)
    table[keys + 1] = [segment_of_body[int(k)] for k in keys]
    index = np.empty(body_ids.shape, dtype=np.int32)  # ids clipped to [-1, largest + 1] fit
    np.clip(body_ids, -1, keys[-1] + 1, out=index)
    index += 1
    out = table[index]
    if SEG_EMPTY == 0:  # SEG_EMPTY where empty: the integers times the 0/1 mask (exact, no masked write)
        return np.multiply(out, ~empty, out=out)
    np.putmask(out, empty, SEG_EMPTY)
    return out


@dataclass(frozen=True)
class View:
    T_world_cam: np.ndarray   # (4, 4)
    depth: np.ndarray         # (H, W) float32 m, clean
    segmentation: np.ndarray  # (H, W) uint16


def objects_visible(segmentation: np.ndarray, min_pixels: int = 1) -> bool:
    """At least one object instance covers ``min_pixels`` pixels."""
    return int(np.count_nonzero(segmentation >= SEG_FIRST_OBJECT)) >= min_pixels


def number_of_images(lambda_i: float, cfg: RenderConfig, rng: np.random.Generator) -> int:
    """n_i ~ Poisson(λ_i), at least ``cfg.min_images`` (eq. 5.2)."""
    return max(int(rng.poisson(lambda_i)), cfg.min_images)


def boxes_outside_frustum(corners_world: np.ndarray, T_world_cam: np.ndarray, K: np.ndarray, width: int,
                          height: int, far: float, margin_px: float = 1.0) -> np.ndarray:
    """Conservative culling: (n, 8, 3) box corners (world, m) -> (n,) bool, True where the
    box certainly projects to no pixel (all corners beyond one plane of the view frustum
    widened by ``margin_px``, or all in front of the camera plane, or all beyond ``far``)."""
    c = np.asarray(corners_world, dtype=np.float64)
    T_cam_world = invert_transform(T_world_cam)
    p = c @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    m = 0.5 + margin_px
    outside = [
        z <= 0.0,                                   # behind the camera
        z > far,                                    # beyond the far plane: depth 0, no segment
        fx * x + (cx + m) * z < 0.0,                # left of u = -m
        (width - 1 + m - cx) * z - fx * x < 0.0,    # right of u = W - 1 + m
        fy * y + (cy + m) * z < 0.0,                # above v = -m
        (height - 1 + m - cy) * z - fy * y < 0.0,   # below v = H - 1 + m
    ]
    return np.any([o.all(axis=-1) for o in outside], axis=0)


# The window pre-check of ``sample_views``: object boxes are grown by this much before they
# are projected (a visual mesh may reach a little beyond the collision hulls the boxes bound),
# and the window is only rendered when it is at most this fraction of the image.
WINDOW_PAD_M = 0.02
WINDOW_MAX_FRACTION = 0.5


def boxes_pixel_window(corners_world: np.ndarray, T_world_cam: np.ndarray, K: np.ndarray, width: int, height: int,
                       pad_m: float = WINDOW_PAD_M, margin_px: int = 2) -> tuple[int, int, int, int] | None:
    """Pixel window (u0, v0, u1, v1) (columns u0..u1-1, rows v0..v1-1) covering the projection
    of every box of (n, 8, 3) world corners, each box's axis-aligned bounds grown by ``pad_m``
    (m) and the window by ``margin_px``, clipped to the image. None when a grown box reaches
    behind the camera plane (its projection bounds nothing) or the window is empty."""
    c = np.asarray(corners_world, dtype=np.float64).reshape(-1, 8, 3)
    if not len(c):
        return None
    lo, hi = c.min(axis=1) - pad_m, c.max(axis=1) + pad_m
    grown = np.stack([np.where(np.array([i, j, k], dtype=bool), hi, lo)
                      for i in (0, 1) for j in (0, 1) for k in (0, 1)], axis=1).reshape(-1, 3)
    T_cam_world = invert_transform(T_world_cam)
    p = grown @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    if (p[:, 2] <= IN_FRONT_M).any():
        return None
    u = K[0, 0] * p[:, 0] / p[:, 2] + K[0, 2]
    v = K[1, 1] * p[:, 1] / p[:, 2] + K[1, 2]
    u0 = int(np.clip(np.floor(u.min()) - margin_px, 0, width))
    u1 = int(np.clip(np.ceil(u.max()) + margin_px + 1, 0, width))
    v0 = int(np.clip(np.floor(v.min()) - margin_px, 0, height))
    v1 = int(np.clip(np.ceil(v.max()) + margin_px + 1, 0, height))
    if u1 <= u0 or v1 <= v0:
        return None
    return u0, v0, u1, v1


def sample_views(world: PhysicsWorld, n_images: int, cfg: RenderConfig, segment_of_body: dict[int, int],
                 sample_origin: Callable[[np.random.Generator], np.ndarray],
                 sample_look_to: Callable[[np.random.Generator], np.ndarray],
                 rng: np.random.Generator, object_corners: np.ndarray | None = None,
                 stats: dict[str, int] | None = None,
                 keep: Callable[[View], View] | None = None) -> tuple[list[View], int]:
    """Render ``n_images`` accepted views (Alg. 5.1 lines 16-27).

    A view is kept if an object is visible; after ``cfg.max_rejections`` rejected
    viewpoints in a row the next one is kept anyway. Returns the views and the
    number of rejected viewpoints. Degenerate (vertical) view directions are
    redrawn, at most ``cfg.max_rejections`` times per view.

    object_corners: optional (n, 8, 3) world corners of boxes bounding the objects. A
    viewpoint whose frustum misses every box is rejected without rendering: it could
    not have shown an object, so the outcome is the same, only cheaper. Otherwise, when
    the boxes (grown by ``WINDOW_PAD_M``) project into a window of at most
    ``WINDOW_MAX_FRACTION`` of the image, that window is rendered first: every object
    pixel of the full image lies in it (TinyRenderer draws a window pixel-identical to the
    same pixels of the full image, measured), so a window without an object pixel rejects
    the viewpoint at a fraction of the cost, and the full image is rendered only for
    viewpoints that are kept.

    stats: optional dict, incremented with the viewpoints rejected by frustum culling
    ("culled") and by the window pre-check ("window_rejected"), and the full renders
    ("full_renders").

    keep: optional; every accepted view is handed to it, in order, and what it returns is
    kept in the result (e.g. the view without its segmentation, which the caller stored).
    """
    counts = stats if stats is not None else {}
    for name in ("culled", "window_rejected", "full_renders"):
        counts.setdefault(name, 0)
    K = intrinsics(cfg)
    views: list[View] = []
    rejected = 0
    in_a_row = 0
    while len(views) < n_images:
        for _ in range(cfg.max_rejections + 1):
            try:
                T = look_at(sample_origin(rng), sample_look_to(rng))
                break
            except DegenerateView:
                continue
        else:
            raise DegenerateView("camera regions only give vertical view directions")
        last_chance = in_a_row >= cfg.max_rejections
        if object_corners is not None and len(object_corners) and not last_chance:
            outside = boxes_outside_frustum(object_corners, T, K, cfg.width, cfg.height, cfg.far_m)
            if outside.all():
                rejected += 1
                in_a_row += 1
                counts["culled"] += 1
                continue
            roi = boxes_pixel_window(object_corners[~outside], T, K, cfg.width, cfg.height)
            if roi is not None and (roi[2] - roi[0]) * (roi[3] - roi[1]) <= WINDOW_MAX_FRACTION * cfg.width * cfg.height:
                _, seg_roi = render(world, T, cfg, segment_of_body, roi)
                if not objects_visible(seg_roi, cfg.min_visible_pixels):
                    rejected += 1
                    in_a_row += 1
                    counts["window_rejected"] += 1
                    continue
        depth, seg = render(world, T, cfg, segment_of_body)
        counts["full_renders"] += 1
        if objects_visible(seg, cfg.min_visible_pixels) or last_chance:
            view = View(T, depth, seg)
            views.append(keep(view) if keep is not None else view)
            in_a_row = 0
        else:
            rejected += 1
            in_a_row += 1
    return views, rejected
