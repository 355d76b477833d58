"""Export to the public GP-net+ training code's layout, and a reader for round trips.

One folder per split; per image ``i`` (numbered ``%07d`` in the order of sorted shard
keys, then image rows), five files, each a zip holding the single array ``arr_0``
(the ``np.savez_compressed`` format, so ``np.load(f)["arr_0"]`` reads it):

- ``depth_image_%07d.npz``    float32 (H, W) noisy depth, m, 0 = invalid;
- ``segmask_image_%07d.npz``  uint8 (H, W): 0 = nothing/floor/furniture, 1 … = object instances;
- ``grasps_%07d.npz``         float64 (N, 12) rows ``[tcp_u, tcp_v, tcp_depth, contact_u, contact_v,
  width, qw, qx, qy, qz, metric, success]``: the TCP projected with the image's K and its
  camera-frame depth, the visible contact pixel, the width (m), R_cam_grasp (wxyz, w ≥ 0) with its
  closing axis x pointing from the visible contact to the hidden one (the stored rotation turned by
  ``schemas.conventions.visible_first``, as in the GP-net+ training view), the grasp-quality metric
  ε_FC and success 0/1;
- ``im_grasp_stats_%07d.npz`` float64 (N, 2) rows ``[tcp_depth, tcp_world_z]``;
- ``im_stats_%07d.npz``       int64 (2,) ``[scene_index, number_of_objects]`` (scene index counted
  over the split's scenes in export order).

The zip entries carry a fixed timestamp, so an export is byte-identical for the same data
(``np.savez_compressed`` would stamp the current time).
"""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import numpy as np

from homegrasp.pipeline.store import open_store
from homegrasp.schemas.conventions import project, visible_first
from homegrasp.schemas.outcomes import SEG_FIRST_OBJECT

from .dataset_root import SCENES_STAGE, committed_shards
from .shards import open_shard, read_all_grasps, read_grasp_offsets, read_scene_objects, read_shard_attrs

FILE_KINDS = ("depth_image", "segmask_image", "grasps", "im_grasp_stats", "im_stats")
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)


def write_npz_arr0(path: str | Path, array: np.ndarray) -> None:
    """Write ``array`` as ``np.savez_compressed(path, array)`` would (key ``arr_0``), with a fixed timestamp."""
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.asarray(array), allow_pickle=False)
    info = zipfile.ZipInfo("arr_0.npy", date_time=_ZIP_TIME)
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = 0o600 << 16
    with zipfile.ZipFile(path, mode="w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr(info, buf.getvalue())


def read_npz_arr0(path: str | Path) -> np.ndarray:
    with np.load(path, allow_pickle=False) as f:
        return f["arr_0"]


def gpnetplus_grasp_rows(K: np.ndarray, T_world_cam: np.ndarray, uv: np.ndarray, tcp_cam: np.ndarray,
                         width: np.ndarray, quat_cam: np.ndarray, eps_fc: np.ndarray,
                         success: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The (N, 12) grasp rows and (N, 2) stats rows of one image (pure; see module docstring).

    K (3, 3) px; T_world_cam (4, 4); uv (N, 2) int contact pixel; tcp_cam (N, 3) m camera frame;
    width (N,) m; quat_cam (N, 4) wxyz as stored (turned here by ``visible_first``); eps_fc (N,);
    success (N,) bool.
    """
    tcp = np.asarray(tcp_cam, dtype=np.float64).reshape(-1, 3)
    z = tcp[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        tcp_uv = project(tcp, K)
    quat = visible_first(quat_cam, tcp, width).astype(np.float64).reshape(-1, 4)
    rows = np.column_stack([tcp_uv, z, np.asarray(uv, np.float64).reshape(-1, 2),
                            np.asarray(width, np.float64), quat,
                            np.asarray(eps_fc, np.float64), np.asarray(success, np.float64)])
    world_z = (tcp @ T_world_cam[:3, :3].T + T_world_cam[:3, 3])[:, 2]
    return rows, np.column_stack([z, world_z])


def segmask_uint8(seg: np.ndarray) -> np.ndarray:
    """(H, W) shard segmentation (0 nothing, 1 floor, 2 furniture, 3 + i instance i) -> GP-net+ mask (0, 1 + i)."""
    seg = np.asarray(seg)
    out = np.where(seg >= SEG_FIRST_OBJECT, seg.astype(np.int64) - (SEG_FIRST_OBJECT - 1), 0)
    if out.max(initial=0) > 255:
        raise ValueError("more than 255 object instances do not fit the uint8 mask")
    return out.astype(np.uint8)


def export_split(shard_dirs: list[Path], out_dir: str | Path) -> int:
    """Export the shards (in the given order) of one split into ``out_dir``; returns the number of images."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    i = 0
    scene_base = 0
    for shard_dir in shard_dirs:
        shard = open_shard(shard_dir)
        attrs = read_shard_attrs(shard)
        offsets = read_grasp_offsets(shard)
        g = read_all_grasps(shard)
        obj_off = read_scene_objects(shard)["object_offsets"]
        n_objects = np.diff(obj_off)
        K_all = np.asarray(shard["images/intrinsics"][...])
        T_all = np.asarray(shard["images/T_world_cam"][...])
        scene_idx = np.asarray(shard["images/scene_index"][...])
        depth_arr, seg_arr = shard["images/depth_noisy"], shard["images/segmentation"]
        for m in range(len(offsets) - 1):
            r = slice(int(offsets[m]), int(offsets[m + 1]))
            rows, stats = gpnetplus_grasp_rows(K_all[m], T_all[m], g["uv"][r], g["tcp_cam"][r], g["width"][r],
                                               g["quat_cam"][r], g["eps_fc"][r], g["success"][r])
            name = f"{i:07d}.npz"
            write_npz_arr0(out_dir / f"depth_image_{name}", np.asarray(depth_arr[m], dtype=np.float32))
            write_npz_arr0(out_dir / f"segmask_image_{name}", segmask_uint8(seg_arr[m]))
            write_npz_arr0(out_dir / f"grasps_{name}", rows)
            write_npz_arr0(out_dir / f"im_grasp_stats_{name}", stats)
            s = int(scene_idx[m])
            write_npz_arr0(out_dir / f"im_stats_{name}", np.array([scene_base + s, int(n_objects[s])], np.int64))
            i += 1
        scene_base += len(attrs.scenes)
    return i


def read_gpnetplus_image(split_dir: str | Path, i: int) -> dict[str, np.ndarray]:
    """The five arrays of exported image ``i``, keyed by FILE_KINDS."""
    split_dir = Path(split_dir)
    return {kind: read_npz_arr0(split_dir / f"{kind}_{i:07d}.npz") for kind in FILE_KINDS}


def count_gpnetplus_images(split_dir: str | Path) -> int:
    return len(list(Path(split_dir).glob("depth_image_*.npz")))


EXPORT_FORMATS = ("gpnetplus",)


def export_dataset(root: str | Path, out_dir: Path, fmt: str = "gpnetplus") -> dict[str, int]:
    """Export every split's committed shards of ``root`` to ``out_dir/<split>``; returns images written per split."""
    if fmt not in EXPORT_FORMATS:
        raise ValueError(f"unknown export format {fmt!r}; allowed: {list(EXPORT_FORMATS)}")
    store = open_store(root)
    out = {}
    for split, keys in sorted(committed_shards(root).items()):
        out[split] = export_split([store.unit_dir(SCENES_STAGE, k) for k in keys], Path(out_dir) / split)
    return out
