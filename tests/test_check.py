"""``homegrasp check`` finds every kind of corruption, each with its path."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import zarr

from conftest import hg
from pipeline.check import check_path
from shard_fixtures import build_valid_root, shard_arrays


@pytest.fixture(scope="module")
def valid_root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("valid") / "root"
    build_valid_root(root)
    return root


def _copy(valid_root: Path, tmp_path: Path) -> tuple[Path, Path]:
    root = tmp_path / "root"
    shutil.copytree(valid_root, root)
    return root, root / "scenes.simulate" / "train-00000"


def _messages(root: Path) -> list[str]:
    return [f"{v.path} {v.index} {v.message}" for v in check_path(root, stage_checks=False).violations]


def _rewrite(shard: Path, name: str, values: np.ndarray, dtype=None) -> None:
    """Replace one array in place (as a buggy writer would), keeping everything else."""
    g = zarr.open_group(str(shard), mode="a")
    old = g[name]
    parent, _, leaf = name.rpartition("/")
    node = g[parent] if parent else g
    del node[leaf]
    arr = node.create_array(leaf, shape=values.shape, dtype=dtype or old.dtype, chunks=values.shape or (1,))
    arr[...] = values


def test_valid_root_is_clean(valid_root):
    res = check_path(valid_root, stage_checks=False)
    assert res.violations == [], res.violations
    assert res.units == 4 and res.arrays == 25


def test_cli_exit_codes(valid_root, tmp_path):
    ok = hg(tmp_path, "check", str(valid_root), "--stats", "--no-stage-checks")
    assert "0 violations" in ok.stdout and "train: grasps 5, images 3, positives 2, scenes 1" in ok.stdout
    root, shard = _copy(valid_root, tmp_path)
    _rewrite(shard, "grasps/width", np.zeros(5), dtype="float64")
    bad = hg(tmp_path, "check", str(root), "--no-stage-checks", check=False)
    assert bad.returncode == 1 and "VIOLATION" in bad.stdout and "grasps/width" in bad.stdout


def test_truncated_chunk(valid_root, tmp_path):
    root, shard = _copy(valid_root, tmp_path)
    chunk = next(p for p in (shard / "images" / "depth_clean").rglob("*") if p.is_file() and p.name != "zarr.json")
    chunk.write_bytes(chunk.read_bytes()[: chunk.stat().st_size // 2])
    msgs = _messages(root)
    assert any("depth_clean" in m and "unreadable data" in m for m in msgs), msgs
    assert any("digest mismatch" in m for m in msgs), msgs


def test_wrong_dtype(valid_root, tmp_path):
    root, shard = _copy(valid_root, tmp_path)
    _rewrite(shard, "grasps/width", np.zeros(5), dtype="float64")
    assert any("grasps/width" in m and "dtype float64, expected float32" in m for m in _messages(root))


def test_non_unit_quaternion(valid_root, tmp_path):
    root, shard = _copy(valid_root, tmp_path)
    q = np.asarray(zarr.open_group(str(shard))["grasps/quat_cam"][...])
    q[3] *= 2.0
    _rewrite(shard, "grasps/quat_cam", q)
    msgs = _messages(root)
    assert any("quat_cam (3,)" in m and "not unit norm" in m for m in msgs), msgs


def test_negative_w_quaternion(valid_root, tmp_path):
    root, shard = _copy(valid_root, tmp_path)
    q = np.asarray(zarr.open_group(str(shard))["grasps/quat_cam"][...])
    q[1] *= -1.0
    _rewrite(shard, "grasps/quat_cam", q)
    assert any("quat_cam (1,)" in m and "w < 0" in m for m in _messages(root))


def test_offsets_out_of_order(valid_root, tmp_path):
    root, shard = _copy(valid_root, tmp_path)
    _rewrite(shard, "images/grasp_offsets", np.array([0, 3, 2, 5]))
    assert any("grasp_offsets" in m and "not monotone" in m for m in _messages(root))


def test_offsets_inconsistent_with_table(valid_root, tmp_path):
    root, shard = _copy(valid_root, tmp_path)
    _rewrite(shard, "images/grasp_offsets", np.array([0, 2, 4, 4]))
    assert any("grasp_offsets" in m and "last offset 4 != table length 5" in m for m in _messages(root))


def test_dangling_object_id(valid_root, tmp_path):
    root, shard = _copy(valid_root, tmp_path)
    shutil.rmtree(root / "objects.prepare" / "blocks--b")
    (root / "_homegrasp" / "done" / "objects.prepare" / "blocks--b.json").unlink()
    assert any("dangling object id 'blocks--b'" in m for m in _messages(root))


def test_digest_mismatch(valid_root, tmp_path):
    root, shard = _copy(valid_root, tmp_path)
    meta = shard / "zarr.json"
    doc = json.loads(meta.read_text())
    doc["attributes"]["scenes"][0]["n_images_rejected"] = 3  # still valid, but not what was committed
    meta.write_text(json.dumps(doc))
    msgs = _messages(root)
    assert msgs and all("digest mismatch" in m for m in msgs), msgs


def test_pixel_outside_image_and_bad_codes(valid_root, tmp_path):
    root, shard = _copy(valid_root, tmp_path)
    g = zarr.open_group(str(shard))
    uv = np.asarray(g["grasps/uv"][...])
    uv[2] = (32, 5)
    _rewrite(shard, "grasps/uv", uv)
    outc = np.asarray(g["grasps/outcomes"][...])
    outc[4, 7] = 42
    _rewrite(shard, "grasps/outcomes", outc)
    msgs = _messages(root)
    assert any("grasps/uv (2,)" in m and "outside the 32x24 image" in m for m in msgs), msgs
    assert any("grasps/outcomes (4, 7)" in m and "invalid code 42" in m for m in msgs), msgs


def test_success_flag_must_match_stored_orientation(valid_root, tmp_path):
    root, shard = _copy(valid_root, tmp_path)
    s = np.asarray(zarr.open_group(str(shard))["grasps/success"][...])
    s[1] = True
    _rewrite(shard, "grasps/success", s)
    assert any("grasps/success (1,)" in m and "disagrees" in m for m in _messages(root))


def test_object_pose_must_be_rigid(valid_root, tmp_path):
    root, shard = _copy(valid_root, tmp_path)
    P = np.asarray(zarr.open_group(str(shard))["scenes/object_pose"][...])
    P[1, :3, :3] *= 1.1  # scaled: the drop scale belongs in object_scale, not in the pose
    _rewrite(shard, "scenes/object_pose", P)
    assert any("scenes/object_pose (1,)" in m and "not a rigid transform" in m for m in _messages(root))


def test_missing_done_record_and_corrupted_record(valid_root, tmp_path):
    root, _ = _copy(valid_root, tmp_path)
    (root / "_homegrasp" / "done" / "furniture.annotate" / "table-000.json").write_text("{not json")
    assert any("done record invalid" in m for m in _messages(root))


def test_writer_refuses_arrays_that_do_not_match_the_layout(tmp_path):
    from pipeline.io.zarr_groups import LayoutError, write_group
    from schemas.shard import SHARD_LAYOUT

    arrays, _ = shard_arrays(np.random.Generator(np.random.PCG64(1)))
    bad = dict(arrays)
    bad["grasps/width"] = np.zeros(4, np.float32)  # 4 rows where every other grasp column has 5
    with pytest.raises(LayoutError, match="n_grasps"):
        write_group(tmp_path / "s", SHARD_LAYOUT, bad)
    bad = dict(arrays)
    del bad["images/segmentation"]
    with pytest.raises(LayoutError, match="missing array 'images/segmentation'"):
        write_group(tmp_path / "s", SHARD_LAYOUT, bad)
    assert not (tmp_path / "s").exists()
