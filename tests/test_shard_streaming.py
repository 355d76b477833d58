"""Image stacks are streamed into the shard as they are made (issue 21, item 1), with the
same bytes as a shard written whole:

- ``GroupWriter`` (image by image, whole zarr shards at a time) against ``write_group``
  (every array at once) for stacks smaller than, equal to and larger than a zarr shard,
  with all-zero images (chunks zarr leaves out) among them; images read back as added;
- a real scene (pybullet drop, renders, noise, grasp test) built with its images streamed
  into the shard writer gives the shard of the same scene built in memory;
- a streamed stack is validated image by image, and the rest at ``close``.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_scenes_stage import _context, _inputs, _site

from homegrasp.pipeline.io.shards import shard_writer, write_shard
from homegrasp.pipeline.io.zarr_groups import GroupWriter, LayoutError, write_group
from homegrasp.pipeline.store import digest_dir
from homegrasp.schemas.config import load_config
from homegrasp.schemas.shard import SHARD_LAYOUT, ShardAttrs
from homegrasp.stages.scenes.rendering import intrinsics
from homegrasp.stages.scenes.scene_simulation import build_scene, shard_arrays

from shard_fixtures import H, W
from shard_fixtures import shard_arrays as fixture_arrays

STACKS = ("images/depth_clean", "images/depth_noisy", "images/segmentation")


def _arrays_with(n_images: int, seed: int) -> dict[str, np.ndarray]:
    """Valid shard arrays (tests/shard_fixtures) with ``n_images`` images of H x W px."""
    rng = np.random.Generator(np.random.PCG64(seed))
    arrays, _ = fixture_arrays(rng)
    n0 = len(arrays["images/depth_clean"])
    pick = np.arange(n_images) % n0
    out = dict(arrays)
    for name in ("images/depth_clean", "images/depth_noisy", "images/segmentation", "images/intrinsics",
                 "images/T_world_cam", "images/scene_index"):
        out[name] = np.ascontiguousarray(arrays[name][pick])
    out["images/depth_clean"] = (out["images/depth_clean"] * (1.0 + 0.01 * np.arange(n_images)[:, None, None])).astype(np.float32)
    out["images/depth_clean"][n_images // 2] = 0.0  # an all-zero image: zarr stores no chunk for it
    counts = np.diff(arrays["images/grasp_offsets"])[pick]
    rows = np.concatenate([np.arange(arrays["images/grasp_offsets"][i], arrays["images/grasp_offsets"][i + 1])
                           for i in pick]).astype(np.int64)
    out["images/grasp_offsets"] = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    for name in [k for k in arrays if k.startswith("grasps/")]:
        out[name] = np.ascontiguousarray(arrays[name][rows])
    return out


@pytest.mark.parametrize("n_images", [5, 16, 37])
def test_streamed_stacks_give_the_bytes_of_a_whole_write(tmp_path, n_images):
    arrays = _arrays_with(n_images, 3)
    attrs = {"schema_version": "1", "note": "x"}
    write_group(tmp_path / "whole", SHARD_LAYOUT, arrays, attrs)
    writer = GroupWriter(tmp_path / "streamed", SHARD_LAYOUT)
    for i in range(n_images):  # interleaved, as a scene adds them
        for name in STACKS:
            assert writer.add_image(name, arrays[name][i]) == i
    for i in (0, n_images // 2, n_images - 1):  # written shards and pending images read back as added
        for name in STACKS:
            assert np.array_equal(writer.image(name, i), arrays[name][i])
    writer.close({k: v for k, v in arrays.items() if k not in STACKS}, attrs)
    assert digest_dir(tmp_path / "streamed") == digest_dir(tmp_path / "whole")


def test_a_streamed_stack_is_validated(tmp_path):
    arrays = _arrays_with(3, 4)
    writer = GroupWriter(tmp_path / "s", SHARD_LAYOUT)
    with pytest.raises(LayoutError, match="NaN"):
        writer.add_image("images/depth_clean", np.full((H, W), np.nan, np.float32))
    writer.add_image("images/depth_noisy", np.zeros((H, W), np.float32))
    with pytest.raises(LayoutError, match="dimension"):
        writer.add_image("images/segmentation", np.zeros((H, W + 1), np.uint16))
    with pytest.raises(LayoutError, match="not an image stack"):
        writer.add_image("grasps/uv", np.zeros((2, 2), np.int32))
    rest = {k: v for k, v in arrays.items() if k != "images/depth_noisy"}
    with pytest.raises(LayoutError, match="n_images"):  # 1 streamed noisy image, 3 everywhere else
        writer.close(rest)
    assert not (tmp_path / "s").exists(), "nothing is written before a shard is complete or close validated"


def test_a_scene_streamed_into_the_shard_gives_the_shard_built_in_memory(tmp_path):
    config = load_config("tiny")
    cfg = config.scenes.render
    K = intrinsics(cfg)

    def shard(name: str, streamed: bool):
        (tmp_path / name).mkdir()
        ctx = _context(tmp_path / name, config)
        images = shard_writer(ctx.out_dir, config.store) if streamed else None
        out = build_scene(ctx, "train-000000", "train", [1, 2], _site(tmp_path / name), _inputs(tmp_path / name),
                          ctx.child_rng(1), images)
        attrs = ShardAttrs(schema_version="1", unit_key=ctx.key, scenes=[out.record], image_width=cfg.width,
                           image_height=cfg.height)
        write_shard(ctx.out_dir, shard_arrays([out], K, cfg.height, cfg.width, streamed=streamed), attrs,
                    config.store, images)
        return ctx.out_dir, out

    whole, in_memory = shard("whole", False)
    streamed, out = shard("streamed", True)
    assert len(out.T_world_cam) == len(in_memory.depth_clean) >= config.scenes.render.min_images
    assert not out.depth_clean and not out.depth_noisy and not out.segmentation
    assert digest_dir(streamed) == digest_dir(whole)
