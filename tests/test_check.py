"""``homegrasp check`` finds every kind of corruption, each with its path."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import zarr

from homegrasp.pipeline.check import check_path
from homegrasp.registry import REGISTRY

from conftest import hg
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
    return [f"{v.path} {v.index} {v.message}" for v in check_path(root, REGISTRY).violations]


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
    res = check_path(valid_root, REGISTRY)
    assert res.violations == [], res.violations
    assert res.units == 4 and res.arrays == 25


@pytest.mark.slow
def test_cli_exit_codes(valid_root, tmp_path):
    ok = hg(tmp_path, "check", str(valid_root), "--stats")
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
    from homegrasp.pipeline.io.zarr_groups import LayoutError, write_group
    from homegrasp.schemas.shard import SHARD_LAYOUT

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


def test_each_fault_is_reported_once_with_path_and_index(valid_root, tmp_path):
    # One fault per invariant family: a layout fault (range), a shard invariant (segmentation
    # beyond the scene's objects) and a cross-unit invariant (success flag vs outcome).
    root, shard = _copy(valid_root, tmp_path)
    g = zarr.open_group(str(shard))
    seg = np.asarray(g["images/segmentation"][...])
    seg[1, 0, 0] = 200
    _rewrite(shard, "images/segmentation", seg)
    s = np.asarray(g["grasps/success"][...])
    s[1] = not s[1]
    _rewrite(shard, "grasps/success", s)
    violations = [v for v in check_path(root, REGISTRY).violations if "digest mismatch" not in v.message]
    where = [(Path(v.path).relative_to(shard).as_posix(), v.index) for v in violations]
    assert sorted(where) == [("grasps/success", (1,)), ("images/segmentation", (1,))], violations


def test_unknown_stage_is_a_violation(valid_root, tmp_path):
    root, _ = _copy(valid_root, tmp_path)
    done = root / "_homegrasp" / "done"
    (done / "scenes.simulat").mkdir()
    shutil.copy(done / "scenes.simulate" / "train-00000.json", done / "scenes.simulat" / "train-00000.json")
    msgs = _messages(root)
    assert any("unknown stage 'scenes.simulat'" in m for m in msgs), msgs


@pytest.mark.slow
def test_misspelt_stage_or_layout_name_is_an_error(valid_root, tmp_path):
    from dataclasses import replace

    from homegrasp.pipeline.stage import StageRegistry, UnitLayout

    with pytest.raises(KeyError, match="unknown stage 'objects.prepar'"):
        REGISTRY.stage("objects.prepar")
    bad = hg(tmp_path, "run", "--preset", "tiny", "--out", str(tmp_path / "r"), "--stages", "objects.prepar",
             check=False)
    assert bad.returncode == 2 and "objects.prepar" in bad.stderr
    # A layout declared at a misspelt group path is reported, never skipped.
    grasps = REGISTRY["scenes.simulate"]
    wrong = replace(grasps, layouts=(UnitLayout("shard", grasps.layouts[0].spec),))
    reg = StageRegistry(tuple(wrong if st.name == wrong.name else st for st in REGISTRY.values()), REGISTRY.module)
    root, shard = _copy(valid_root, tmp_path)
    msgs = [f"{v.path} {v.message}" for v in check_path(root, reg).violations]
    assert any(f"{shard}/shard" in m and "not a readable Zarr v3 group" in m for m in msgs), msgs
    with pytest.raises(ValueError, match="registered twice"):
        StageRegistry((grasps, grasps), REGISTRY.module)


def test_corrupt_array_metadata_is_a_violation_not_a_crash(valid_root, tmp_path):
    root, shard = _copy(valid_root, tmp_path)
    meta = shard / "images" / "depth_clean" / "zarr.json"
    meta.write_text("{garbage")
    msgs = _messages(root)
    hits = [m for m in msgs if m.startswith(f"{meta} ") and "unreadable array metadata" in m]
    assert len(hits) == 1, msgs
    # the other arrays of the shard are still checked: a wrong dtype elsewhere is found too
    _rewrite(shard, "grasps/width", np.zeros(5), dtype="float64")
    assert any("grasps/width" in m and "dtype float64, expected float32" in m for m in _messages(root))
