"""A look at one image of a dataset root (``homegrasp inspect``): noisy depth, segmentation and
the visible grasp contacts with their approach directions, and the dataset's own gripper drawn
closed on a few of the successful grasps, as a PNG of ``INSPECT_SIZE_PX``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from homegrasp.pipeline.io.dataset_root import SCENES_STAGE
from homegrasp.pipeline.io.figures import figure, png_bytes
from homegrasp.pipeline.io.shards import open_shard, read_grasp_offsets, read_grasps_of_image, read_image
from homegrasp.pipeline.store import open_store
from homegrasp.schemas.conventions import deproject, make_transform, project, quat_to_matrix
from homegrasp.schemas.gripper import GripperSpec
from homegrasp.schemas.outcomes import SEG_FIRST_OBJECT
from homegrasp.schemas.tolerances import IN_FRONT_M
from homegrasp.stages.objects.object_figures import gripper_segments, pick_grasps
from homegrasp.stages.sim.gripper_model import GripperModel
from homegrasp.training.colormap import depth_to_jet

INSPECT_SIZE_PX = (1500, 450)   # (width, height)


def approach_segments(K: np.ndarray, uv: np.ndarray, contact_depth: np.ndarray, quat_cam: np.ndarray,
                      length_m: float = 0.03) -> np.ndarray:
    """Image segments from each visible contact back along its approach direction.

    K (3, 3); uv (N, 2) contact pixels; contact_depth (N,) camera-frame z (m); quat_cam
    (N, 4) wxyz R_cam_grasp. The gripper arrives along +z of the grasp frame, so the
    segment runs from the contact to contact - length_m * z_grasp (where the fingers come
    from). Returns (N, 2, 2) float pixel (u, v) start/end; NaN where the end is behind the camera.
    """
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    d = np.asarray(contact_depth, dtype=np.float64)
    p = deproject(uv, d, K)
    z_axis = quat_to_matrix(np.asarray(quat_cam, dtype=np.float64).reshape(-1, 4))[:, :, 2]
    end = p - length_m * z_axis
    end_uv = np.where(end[:, 2:3] > IN_FRONT_M, project(np.where(end[:, 2:3] > IN_FRONT_M, end, 1.0), K), np.nan)
    return np.stack([uv, end_uv], 1)


def hand_segments(K: np.ndarray, gripper: GripperSpec | GripperModel, tcp_cam: np.ndarray, quat_cam: np.ndarray,
                  width: np.ndarray) -> np.ndarray:
    """Image segments of ``gripper`` closed on each grasp record: its pieces' edges
    (``object_figures.gripper_segments``) at T_cam_tcp = (R(quat_cam), tcp_cam), projected with
    K (3, 3). tcp_cam (N, 3) m, quat_cam (N, 4) wxyz R_cam_grasp, width (N,) m.
    Returns (S, 2, 2) pixel (u, v) segments; those with an end behind the camera are left out."""
    out = []
    for t, q, w in zip(np.asarray(tcp_cam, dtype=np.float64).reshape(-1, 3),
                       np.asarray(quat_cam, dtype=np.float64).reshape(-1, 4), np.asarray(width, dtype=np.float64)):
        seg = gripper_segments(gripper, make_transform(quat_to_matrix(q), t), float(w))    # (s, 2, 3) camera frame
        front = (seg[:, :, 2] > IN_FRONT_M).all(axis=1)
        out.append(project(seg[front].reshape(-1, 3), K).reshape(-1, 2, 2))
    return np.concatenate(out) if out else np.zeros((0, 2, 2))


def render_inspection(root: str | Path, shard: str | None = None, image: int | None = None,
                      depth_range: tuple[float, float] = (0.2, 1.5),
                      gripper: GripperSpec | GripperModel | None = None, hands: int = 3) -> bytes:
    """PNG (INSPECT_SIZE_PX) of one image: noisy depth (jet), segmentation, and the visible contacts
    (green = successful, red = failed) with a short line towards where the gripper comes from;
    with ``gripper`` (the dataset's: a box preset or a hand from its description), the hand
    closed on ``hands`` of the successful grasps (spread over the image's records), in blue."""
    from matplotlib.collections import LineCollection

    store = open_store(root)
    keys = store.committed_keys(SCENES_STAGE)
    if not keys:
        raise FileNotFoundError(f"{root}: no committed {SCENES_STAGE} shard")
    shard = shard or keys[0]
    if shard not in keys:
        raise KeyError(f"shard {shard!r} is not committed; committed: {keys[:5]}{' …' if len(keys) > 5 else ''}")
    group = open_shard(store.unit_url(SCENES_STAGE, shard))
    offsets = read_grasp_offsets(group)
    n_images = len(offsets) - 1
    image = 0 if image is None else int(image)
    if not 0 <= image < n_images:
        raise IndexError(f"image {image} out of range: shard {shard} has {n_images} images")
    img = read_image(group, image)
    g = read_grasps_of_image(group, image, offsets)
    fig = figure(INSPECT_SIZE_PX)
    axes = [fig.add_axes((0.01 + k / 3, 0.02, 1 / 3 - 0.02, 0.88)) for k in range(3)]
    axes[0].imshow(depth_to_jet(img["depth_noisy"], depth_range), interpolation="nearest")
    axes[0].set_title(f"noisy depth, jet over [{depth_range[0]}, {depth_range[1]}] m")
    seg = img["segmentation"].astype(np.int64)
    colours = np.array([[0, 0, 0], [110, 110, 110], [185, 160, 120]], dtype=np.uint8)
    rng = np.random.Generator(np.random.PCG64(7))  # fixed palette for the instances, same every run
    palette = np.concatenate([colours, rng.integers(60, 255, size=(max(int(seg.max()) - 2, 1), 3))]).astype(np.uint8)
    axes[1].imshow(palette[np.clip(seg, 0, len(palette) - 1)], interpolation="nearest")
    axes[1].set_title(f"segmentation ({int((np.unique(seg) >= SEG_FIRST_OBJECT).sum())} objects visible)")
    # contacts over the clean depth: visibility was judged on it, and noise drop-outs would hide the objects
    grey = np.clip(img["depth_clean"], depth_range[0], depth_range[1])
    axes[2].imshow(grey, cmap="gray", interpolation="nearest", vmin=depth_range[0], vmax=depth_range[1])
    succ = g["success"].astype(bool)
    segs = approach_segments(img["intrinsics"], g["uv"], g["contact_depth"], g["quat_cam"])
    ok = np.isfinite(segs).all(axis=(1, 2))
    for mask, colour, label in ((~succ, "#e41a1c", "failed"), (succ, "#4daf4a", "successful")):
        m = mask & ok
        axes[2].add_collection(LineCollection(segs[m], colors=colour, linewidths=0.8))
        axes[2].scatter(g["uv"][mask, 0], g["uv"][mask, 1], s=6, c=colour, label=f"{label} ({int(mask.sum())})")
    if gripper is not None and succ.any():
        rows = np.flatnonzero(succ)[pick_grasps(np.zeros(int(succ.sum())), hands)]  # spread over the records
        drawn = hand_segments(img["intrinsics"], gripper, g["tcp_cam"][rows], g["quat_cam"][rows], g["width"][rows])
        axes[2].add_collection(LineCollection(list(drawn), colors="#377eb8", linewidths=0.5,
                                              label=f"gripper on {len(rows)} successful grasps"))
    axes[2].set_xlim(-0.5, seg.shape[1] - 0.5)
    axes[2].set_ylim(seg.shape[0] - 0.5, -0.5)
    axes[2].legend(loc="lower right", fontsize=7)
    axes[2].set_title("visible contacts on clean depth; lines: approach")
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f"{shard} image {image} (scene {img['scene']['scene_id']}, furniture {img['scene']['furniture_id']})",
                 fontsize=10)
    return png_bytes(fig)
