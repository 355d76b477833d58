"""Scene shards (``schemas.shard.SHARD_LAYOUT``): the output of one ``scenes.simulate`` unit.

The shard group is the unit directory itself (``<root>/scenes.simulate/<key>/``).
Readers open it lazily and read whole columns (zarr costs ~2 ms per call, so never
row by row): an image's grasps are one slice of each ``grasps/*`` column.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import zarr

from homegrasp.schemas.config.engine import StoreConfig
from homegrasp.schemas.shard import SHARD_LAYOUT, ShardAttrs

from .zarr_groups import GroupWriter, read_group

SHARD_SCHEMA_VERSION = "1"
IMAGE_ARRAYS = ("depth_clean", "depth_noisy", "segmentation", "intrinsics", "T_world_cam", "scene_index")
GRASP_ARRAYS = tuple(a.name for a in SHARD_LAYOUT.subgroup("grasps").arrays)


def shard_writer(out_dir: str | Path, store_config: StoreConfig) -> GroupWriter:
    """A writer of one shard into ``out_dir`` (absent or an empty directory): image stacks
    ("images/depth_clean", "images/depth_noisy", "images/segmentation") can be streamed into it
    image by image (``add_image``) before ``write_shard(..., writer=)`` writes the rest."""
    return GroupWriter(Path(out_dir), SHARD_LAYOUT, zstd_level=store_config.zstd_level,
                       images_per_shard=store_config.images_per_zarr_shard)


def write_shard(out_dir: str | Path, arrays: dict[str, np.ndarray], attrs: ShardAttrs, store_config: StoreConfig,
                writer: GroupWriter | None = None) -> None:
    """Write one shard into ``out_dir`` (absent or an empty directory, e.g. a unit's out_dir).

    arrays: "group/array" paths of SHARD_LAYOUT ("images/depth_clean", "grasps/uv", ...),
    without the stacks already streamed into ``writer`` (``shard_writer`` of this out_dir).
    The bytes do not depend on which stacks were streamed.
    """
    (writer or shard_writer(out_dir, store_config)).close(arrays, attrs.model_dump(mode="json"))


def open_shard(path: str | Path) -> zarr.Group:
    """The shard group, read-only; arrays are read lazily (``shard['images/depth_noisy'][i]``)."""
    return read_group(path)


def read_shard_attrs(shard: zarr.Group) -> ShardAttrs:
    return ShardAttrs.model_validate(dict(shard.attrs))


def read_image(shard: zarr.Group, i: int) -> dict[str, Any]:
    """Image ``i``: depth_clean, depth_noisy (H, W) float32 m, segmentation (H, W) uint16,
    intrinsics (3, 3), T_world_cam (4, 4), scene_index int, and ``scene`` (its SceneRecord dict)."""
    out: dict[str, Any] = {name: np.asarray(shard[f"images/{name}"][i]) for name in IMAGE_ARRAYS}
    out["scene_index"] = int(out["scene_index"])
    out["scene"] = dict(shard.attrs)["scenes"][out["scene_index"]]
    return out


def read_grasps_of_image(shard: zarr.Group, i: int, offsets: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The visible grasp records of image ``i`` as columns (one read per column).

    Pass ``offsets`` (``read_grasp_offsets(shard)``) when reading many images, to avoid
    re-reading it each time.
    """
    off = read_grasp_offsets(shard) if offsets is None else offsets
    a, b = int(off[i]), int(off[i + 1])
    return {name: np.asarray(shard[f"grasps/{name}"][a:b]) for name in GRASP_ARRAYS}


def read_grasp_offsets(shard: zarr.Group) -> np.ndarray:
    """(n_images + 1,) int64 row offsets of each image's grasps."""
    return np.asarray(shard["images/grasp_offsets"][...], dtype=np.int64)


def read_all_grasps(shard: zarr.Group) -> dict[str, np.ndarray]:
    """Every grasp column of the shard, whole."""
    return {name: np.asarray(shard[f"grasps/{name}"][...]) for name in GRASP_ARRAYS}


def read_scene_objects(shard: zarr.Group) -> dict[str, np.ndarray]:
    """scenes/object_offsets, object_pose, object_scale as whole arrays."""
    return {name: np.asarray(shard[f"scenes/{name}"][...]) for name in ("object_offsets", "object_pose", "object_scale")}
