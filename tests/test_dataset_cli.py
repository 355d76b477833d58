"""homegrasp inspect / stats / export on an engine-committed root of hand-built shards."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from homegrasp.cli.app import app
from homegrasp.cli.options import root_config
from homegrasp.pipeline.io.export_gpnetplus import count_gpnetplus_images, export_dataset, read_gpnetplus_image
from homegrasp.pipeline.io.zarr_groups import read_group
from homegrasp.pipeline.store import open_store
from homegrasp.schemas.config import load_config
from homegrasp.schemas.conventions import quat_to_matrix, visible_first
from homegrasp.schemas.gripper import GRIPPER_PRESETS
from homegrasp.stages.dataset.dataset_stats import STATS_SIZE_PX, THESIS, calibration_rows, compute_stats, headline
from homegrasp.stages.dataset.inspection import INSPECT_SIZE_PX, approach_segments, hand_segments, render_inspection
from homegrasp.stages.sim.gripper_model import load_gripper

from stage_runs import run_stages_for_test

FIXTURE = str(Path(__file__).resolve().parent / "dataset_fixtures.py")


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("cli") / "root"
    cfg = load_config("tiny", overrides={"run": {"split": "all"}})
    run_stages_for_test(root, cfg, stages=["scenes.simulate"], plugins=(FIXTURE,))
    return root


def _png_size(path: Path) -> tuple[int, int]:
    with Image.open(path) as im:
        im.load()
        return im.size


def test_inspect_writes_png_of_expected_size(root, tmp_path):
    out = tmp_path / "insp.png"
    res = CliRunner().invoke(app, ["inspect", str(root), "--shard", "train-00001", "--image", "2", "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert _png_size(out) == INSPECT_SIZE_PX
    with Image.open(out) as im:
        px = np.asarray(im.convert("RGB"))
    assert px.std() > 10                                                   # not a blank canvas
    gripper = load_gripper(root_config(root).gripper)
    assert render_inspection(root, "train-00001", 2, gripper=gripper) == out.read_bytes()   # deterministic
    bad = CliRunner().invoke(app, ["inspect", str(root), "--image", "99", "-o", str(tmp_path / "x.png")])
    assert bad.exit_code == 2 and "out of range" in bad.output


def test_hand_segments_enclose_the_contacts_along_the_closing_axis():
    """The hand drawn by ``inspect``: PAL closed to 4 cm on a grasp 0.5 m in front of the camera
    encloses both contacts along the grasp's closing axis (camera x, then camera y when the grasp
    turns 90° about its approach axis), and reaches back towards the camera along the approach."""
    K = np.array([[100.0, 0, 50], [0, 100.0, 40], [0, 0, 1]])
    pal = GRIPPER_PRESETS["pal"]
    for q, axis in ((np.array([1.0, 0, 0, 0]), 0), (np.array([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)]), 1)):
        seg = hand_segments(K, pal, np.array([[0.0, 0.0, 0.5]]), q[None], np.array([0.04])).reshape(-1, 2)
        c = 100 * 0.02 / 0.5                                   # the contacts, 2 cm either side of the TCP
        centre = (50, 40)[axis]
        assert seg[:, axis].min() < centre - c and seg[:, axis].max() > centre + c
        other = 1 - axis
        assert np.ptp(seg[:, axis]) > np.ptp(seg[:, other]) * 0.5


def test_approach_segments_point_back_along_approach():
    K = np.array([[100.0, 0, 50], [0, 100.0, 40], [0, 0, 1]])
    # approach along +x of the camera (grasp z = camera x): fingers come from the left (smaller u)
    q = np.array([[np.cos(np.pi / 4), 0, np.sin(np.pi / 4), 0]])
    seg = approach_segments(K, np.array([[50, 40]]), np.array([0.5]), q, length_m=0.05)
    assert seg[0, 0].tolist() == [50, 40]
    assert seg[0, 1, 0] == pytest.approx(50 - 100 * 0.05 / 0.5) and seg[0, 1, 1] == pytest.approx(40)


def test_stats_outputs(root, tmp_path):
    out = tmp_path / "stats"
    res = CliRunner().invoke(app, ["stats", str(root), "-o", str(out)])
    assert res.exit_code == 0, res.output
    for name in ("grasps_per_beta.png", "outcomes.png", "density.png", "coverage.png"):
        assert _png_size(out / name) == STATS_SIZE_PX and (out / name).stat().st_size > 5000
    md = (out / "summary.md").read_text()
    st = compute_stats(root)
    assert st["splits"]["train"]["images"] == 8 and st["splits"]["val"]["images"] == 4
    assert "| train | 2 | 4 | 8 | 480 |" in md                          # shards, scenes, images, grasps
    assert sum(st["outcome_counts"].values()) == st["outcome_total"] == 12 * 960
    assert int(st["beta_n"].sum()) == 960


def test_stats_prints_the_calibration_against_the_thesis(root, tmp_path):
    res = CliRunner().invoke(app, ["stats", str(root), "-o", str(tmp_path / "stats")])
    assert res.exit_code == 0, res.output
    st = compute_stats(root)
    h = headline(st)
    tot = {k: sum(r[k] for r in st["splits"].values()) for k in ("images", "grasps", "positives")}
    assert h["visible_grasps_per_image"] == pytest.approx(tot["grasps"] / tot["images"])
    assert h["positives_per_image"] == pytest.approx(tot["positives"] / tot["images"])
    assert h["pr"] == pytest.approx(tot["positives"] / tot["grasps"])
    shares = {k: v for k, v in h.items() if k.startswith("share_")}
    assert set(shares) == {f"share_{n}" for n in st["outcome_counts"]} and sum(shares.values()) == pytest.approx(1.0)
    rows = {name: (ours, thesis, ref) for name, ours, thesis, ref in calibration_rows(st)}
    assert list(rows)[:len(THESIS)] == list(THESIS) and set(shares) <= set(rows)
    assert rows["visible_grasps_per_image"][1] == 108.6 and rows["positives_per_image"][1] == 10.5
    assert rows["pr"][1] == pytest.approx(0.0967, abs=1e-4) and "§5.2.3" in rows["pr"][2]
    assert rows["objects_per_m2"][1] == 6.0 and "Fig. 5.7" in rows["objects_per_m2"][2]
    assert rows["images_per_m3"][1] == 100.0 and "Fig. 5.9" in rows["images_per_m3"][2]
    assert rows["share_success"][1] is None                             # the thesis reports none for its dataset
    printed = res.output.splitlines()
    assert printed[0] == "| statistic | this dataset | thesis | thesis source |"
    line = next(ln for ln in printed if ln.startswith("| pr |"))
    assert line.split(" | ")[1:3] == [f"{h['pr']:.3f}", "0.097"]
    line = next(ln for ln in printed if ln.startswith("| visible_grasps_per_image |"))
    assert line.split(" | ")[1:3] == [f"{h['visible_grasps_per_image']:.1f}", "108.6"]
    assert next(ln for ln in printed if ln.startswith("| share_success |")).split(" | ")[2] == "-"
    assert "## Against the thesis" in (tmp_path / "stats" / "summary.md").read_text()


def test_export_round_trips_a_shard(root, tmp_path):
    out = tmp_path / "export"
    res = CliRunner().invoke(app, ["export", str(root), "--format", "gpnetplus", "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert count_gpnetplus_images(out / "train") == 8 and count_gpnetplus_images(out / "test") == 4
    g = read_group(open_store(root).unit_dir("scenes.simulate", "train-00001"))
    offsets = np.asarray(g["images/grasp_offsets"][...])
    K = np.asarray(g["images/intrinsics"][...])
    T = np.asarray(g["images/T_world_cam"][...])
    cols = {k: np.asarray(g[f"grasps/{k}"][...]) for k in ("uv", "tcp_cam", "width", "quat_cam", "eps_fc", "success")}
    n_turned = n_kept = 0
    for m in range(4):
        ex = read_gpnetplus_image(out / "train", 4 + m)                     # train-00000 holds images 0-3
        assert ex["depth_image"].dtype == np.float32
        assert np.array_equal(ex["depth_image"], np.asarray(g["images/depth_noisy"][m]))
        seg = np.asarray(g["images/segmentation"][m]).astype(int)
        assert ex["segmask_image"].dtype == np.uint8
        assert np.array_equal(ex["segmask_image"], np.where(seg >= 3, seg - 2, 0))
        r = slice(offsets[m], offsets[m + 1])
        rows = ex["grasps"]
        assert rows.dtype == np.float64 and rows.shape == (offsets[m + 1] - offsets[m], 12)
        tcp = cols["tcp_cam"][r].astype(np.float64)
        assert np.allclose(rows[:, 0], K[m, 0, 0] * tcp[:, 0] / tcp[:, 2] + K[m, 0, 2])
        assert np.allclose(rows[:, 1], K[m, 1, 1] * tcp[:, 1] / tcp[:, 2] + K[m, 1, 2])
        assert np.array_equal(rows[:, 2], tcp[:, 2])
        assert np.array_equal(rows[:, 3:5], cols["uv"][r].astype(np.float64))
        assert np.array_equal(rows[:, 5], cols["width"][r].astype(np.float64))
        # the stored grasp, its closing axis turned (visible_first, as in the training view) to point from
        # the visible contact to the hidden one: the same grasp, R or R · Rz(180°)
        q_st, w = cols["quat_cam"][r].astype(np.float64), cols["width"][r].astype(np.float64)
        R_st, R_ex = quat_to_matrix(q_st), quat_to_matrix(rows[:, 6:10])
        turned = np.all(np.isclose(R_ex, R_st @ np.diag([-1.0, -1.0, 1.0]), atol=1e-6), axis=(1, 2))
        kept = np.all(np.isclose(R_ex, R_st, atol=1e-6), axis=(1, 2))
        assert np.all(turned ^ kept)
        n_turned += int(turned.sum())
        n_kept += int(kept.sum())
        half = 0.5 * w[:, None] * R_ex[:, :, 0]
        assert np.all(np.linalg.norm(tcp - half, axis=1) <= np.linalg.norm(tcp + half, axis=1))
        assert np.array_equal(rows[:, 6:10], visible_first(q_st, tcp, w).astype(np.float64))
        assert np.all(rows[:, 6] >= 0) and np.allclose(np.linalg.norm(rows[:, 6:10], axis=1), 1.0)
        assert np.array_equal(rows[:, 10], cols["eps_fc"][r].astype(np.float64))
        assert np.array_equal(rows[:, 11], cols["success"][r].astype(np.float64))
        world = tcp @ T[m, :3, :3].T + T[m, :3, 3]
        assert np.allclose(ex["im_grasp_stats"], np.column_stack([tcp[:, 2], world[:, 2]]))
        scene = int(np.asarray(g["images/scene_index"][...])[m])
        assert ex["im_stats"].tolist() == [2 + scene, 2]                  # train-00000 holds scenes 0-1
        with np.load(out / "train" / f"grasps_{4 + m:07d}.npz") as f:     # what the GP-net+ code does
            assert list(f.keys()) == ["arr_0"]
    assert n_turned and n_kept                                              # both cases exercised
    # byte-identical on a second export
    out2 = tmp_path / "export2"
    export_dataset(root, out2)

    def h(d):
        return hashlib.sha256(b"".join(p.read_bytes() for p in sorted(d.rglob("*.npz")))).hexdigest()

    assert h(out) == h(out2)
    bad = CliRunner().invoke(app, ["export", str(root), "--format", "vgn", "-o", str(tmp_path / "x")])
    assert bad.exit_code == 2 and "unknown export format" in bad.output


@pytest.mark.slow
def test_real_tiny_dataset_end_to_end(tmp_path, tiny_dataset):
    """The real pipeline (tiny preset, train split), then balance, loader, inspect, stats and export on it."""
    from homegrasp.training.loader import GraspDataset

    root = tiny_dataset
    store = open_store(root)
    assert store.committed_keys("dataset.balance") == ["default.train"]
    shards = store.committed_keys("scenes.simulate")
    n_images = sum(len(np.asarray(read_group(store.unit_dir("scenes.simulate", k))["images/scene_index"][...]))
                   for k in shards)
    ds = GraspDataset(str(root), "train")
    every = GraspDataset(str(root), "train", max_contact_error_m=None)  # every success label kept
    assert len(ds) == len(every) == n_images > 0
    n_pos = n_all = 0
    for i in range(len(ds)):
        it, it_all = ds[i], every[i]
        assert not (it["success"] & it["negative"]).any()
        assert np.all(it["width"][it["success"]] <= 1.0 + 1e-6)            # ν = w / 0.08 for successes
        assert not (it["success"] & ~it_all["success"]).any()              # the depth rule only removes labels
        n_pos += int(it["success"].sum())
        n_all += int(it_all["success"].sum())
    st = compute_stats(root)
    assert n_all == st["splits"]["train"]["positives"]                    # one record per pixel
    assert 0 < n_pos <= n_all
    out = tmp_path / "insp.png"
    assert CliRunner().invoke(app, ["inspect", str(root), "-o", str(out)]).exit_code == 0
    assert _png_size(out) == INSPECT_SIZE_PX
    res = CliRunner().invoke(app, ["stats", str(root), "-o", str(tmp_path / "stats")])
    assert res.exit_code == 0 and _png_size(tmp_path / "stats" / "density.png") == STATS_SIZE_PX
    assert "objects per m² of workspace: median" in (tmp_path / "stats" / "summary.md").read_text()
    assert export_dataset(root, tmp_path / "export") == {"train": n_images}
    assert len(GraspDataset(str(root), "train", view="vgqcnn", balanced="default")) > 0
