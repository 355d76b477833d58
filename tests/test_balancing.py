"""dataset.balance: thesis §3.3.2 rates, pr* per beta bin, uniform (phi, beta) cells, no duplicates, stage output."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from homegrasp.pipeline.io.balance import read_report, read_selection
from homegrasp.pipeline.io.zarr_groups import read_group
from homegrasp.pipeline.store import open_store
from homegrasp.registry import REGISTRY
from homegrasp.schemas.config import load_config
from homegrasp.schemas.config.balance import BalanceConfig
from homegrasp.stages.dataset.balancing import (
    adjust_positivity,
    balance_records,
    bin_edges,
    bin_index,
    camera_inclination,
    cell_counts,
    positivity_rates,
)

from stage_runs import run_stages_for_test

FIXTURE = str(Path(__file__).resolve().parent / "dataset_fixtures.py")


def _rng(seed: int) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(seed))


def synthetic_table(n: int, seed: int = 3):
    """Records with beta-dependent positivity 0.45 cos²(beta/2) (top grasps succeed more) and many side grasps."""
    rng = _rng(seed)
    beta = np.arccos(rng.uniform(-1.0, 1.0, n))
    phi = np.radians(rng.uniform(0.0, 80.0, n))
    psi = np.radians(rng.uniform(0.0, 180.0, n))
    success = rng.random(n) < 0.45 * np.cos(beta / 2) ** 2
    return beta, psi, success, phi


def test_rates_follow_the_thesis_formula():
    pr_star = 0.19
    n = np.array([100, 100, 100, 100, 0])
    n_pos = np.array([6, 19, 50, 0, 0])
    rate_neg, rate_pos = positivity_rates(n, n_pos, pr_star)
    pr = 0.06
    assert rate_neg[0] == pytest.approx((100 / 19 * pr - pr) / (1 - pr))   # thesis eq. with pr* = 19/100
    assert rate_pos[0] == 1.0                                             # 1/rate_neg > 1 is capped
    assert rate_neg[1] == pytest.approx(1.0) and rate_pos[1] == pytest.approx(1.0)
    assert rate_neg[2] == 1.0 and rate_pos[2] == pytest.approx((1 - 0.5) / (0.5 / pr_star - 0.5))
    assert rate_neg[3] == 0.0                                             # no positive: cannot reach pr*
    assert rate_neg[4] == 1.0 and rate_pos[4] == 1.0                      # empty bin untouched
    for rn, rp, p in zip(rate_neg[:3], rate_pos[:3], n_pos[:3] / 100):
        assert p * rp / (p * rp + (1 - p) * rn) == pytest.approx(pr_star)  # the rates land exactly on pr*


def test_bins_and_inclination():
    edges = bin_edges(0.0, 180.0, 5.0)
    assert len(edges) == 37 and edges[-1] == 180.0
    idx = bin_index(np.radians([0.0, 4.999, 5.0, 180.0, 181.0]), edges)
    assert idx.tolist() == [0, 0, 1, 35, -1]
    down = np.eye(4)
    down[:3, :3] = np.diag([1.0, -1.0, -1.0])          # optical axis -z_world: looking straight down
    level = np.eye(4)
    level[:3, :3] = np.column_stack([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # x level, y down, z forward
    phi = camera_inclination(np.stack([down, level]))
    assert phi == pytest.approx([0.0, np.pi / 2])


def test_positivity_reaches_target_in_every_bin_and_never_duplicates():
    beta, psi, success, phi = synthetic_table(300_000)
    cfg = BalanceConfig(drop_psi_ge_90=False, uniform_phi_beta=False)
    res = balance_records(beta, psi, success, phi, cfg, _rng(5))
    edges = res.beta_edges_deg
    nb = len(edges) - 1
    before_pr = np.bincount(res.beta_bin, weights=success, minlength=nb) / np.bincount(res.beta_bin, minlength=nb)
    assert before_pr[0] > 0.4 and before_pr[-3] < 0.05      # the table really is unbalanced
    kept = res.keep
    n = np.bincount(res.beta_bin[kept], minlength=nb)
    n_pos = np.bincount(res.beta_bin[kept], weights=success[kept], minlength=nb)
    enough = n >= 200
    assert enough.sum() >= 30
    assert np.all(np.abs(n_pos[enough] / n[enough] - 0.19) <= 0.02)
    # subset of the input: a boolean mask can't duplicate; and only one class per bin is thinned
    assert kept.sum() < len(kept)
    for b in range(nb):
        in_b = res.beta_bin == b
        if before_pr[b] < 0.19:
            assert np.all(kept[in_b & success])             # positives all kept, negatives thinned
        else:
            assert np.all(kept[in_b & ~success])


def test_uniform_cells_keep_target_rate_and_counts():
    beta, psi, success, phi = synthetic_table(400_000, seed=11)
    cfg = BalanceConfig(beta_bin_deg=10.0, phi_bin_deg=20.0, phi_range_deg=(0.0, 80.0), min_cell_records=200)
    res = balance_records(beta, psi, success, phi, cfg, _rng(7))
    assert not np.any(res.keep & (psi >= np.pi / 2))       # step 1
    cells = cell_counts(res, res.keep)
    nonzero = cells[cells > 0]
    assert res.cell_target > 50
    assert np.all(nonzero == res.cell_target)              # uniform over every kept (phi, beta) cell
    assert (cells > 0).sum() >= 20
    nb = len(res.beta_edges_deg) - 1
    n = np.bincount(res.beta_bin[res.keep], minlength=nb)
    n_pos = np.bincount(res.beta_bin[res.keep], weights=success[res.keep], minlength=nb)
    ok = n > 0
    assert np.all(np.abs(n_pos[ok] / n[ok] - 0.19) <= 0.02)
    assert np.all(res.keep <= res.masks["after_positivity"])  # each step only removes


def test_exact_counts_and_determinism():
    beta_bin = np.repeat([0, 1], 1000)
    success = np.zeros(2000, dtype=bool)
    success[:50] = True           # bin 0: pr 0.05
    success[1000:1600] = True     # bin 1: pr 0.6
    a, rn, rp = adjust_positivity(beta_bin, success, 2, 0.19, _rng(1))
    b, _, _ = adjust_positivity(beta_bin, success, 2, 0.19, _rng(1))
    assert np.array_equal(a, b)
    assert a[:50].all() and a[50:1000].sum() == int(np.rint(rn[0] * 950))
    assert a[1600:].all() and a[1000:1600].sum() == int(np.rint(rp[1] * 600))
    assert a[:1000].sum() and abs(success[:1000][a[:1000]].mean() - 0.19) < 0.005


def test_stage_writes_selection_and_report(tmp_path):
    cfg = load_config("tiny", overrides={"run": {"split": "all"}, "balance": {
        "name": "coarse", "beta_bin_deg": 30, "phi_bin_deg": 90, "min_cell_records": 3}})
    root = tmp_path / "root"
    run_stages_for_test(root, cfg, stages=["scenes.simulate", "dataset.balance"], plugins=(FIXTURE,))
    store = open_store(root)
    assert store.committed_keys("dataset.balance") == ["coarse.test", "coarse.train", "coarse.val"]
    cols, attrs = read_selection(store.unit_dir("dataset.balance", "coarse.train"))
    assert attrs.view == "coarse" and attrs.split == "train" and attrs.shard_keys == ["train-00000", "train-00001"]
    assert len(cols["grasp_row"]) == attrs.n_records_after > 0
    pairs = cols["shard"].astype(np.int64) * 10**9 + cols["grasp_row"]
    assert len(np.unique(pairs)) == len(pairs) and np.all(np.diff(pairs) > 0)   # sorted, no duplicates
    for s, key in enumerate(attrs.shard_keys):                                  # selected rows agree with shards
        g = read_group(store.unit_dir("scenes.simulate", key))
        offsets = np.asarray(g["images/grasp_offsets"][...])
        psi = np.asarray(g["grasps/psi"][...])
        rows = cols["grasp_row"][cols["shard"] == s]
        imgs = cols["image_row"][cols["shard"] == s]
        assert np.all(offsets[imgs] <= rows) and np.all(rows < offsets[imgs + 1])
        assert np.all(psi[rows] < np.pi / 2)
    cells = np.array(attrs.cells_after)
    assert np.all(cells[cells > 0] == attrs.cell_target)
    csv_text, md, png = read_report(store.unit_dir("dataset.balance", "coarse.train"))
    assert csv_text.splitlines()[0].startswith("beta_lo_deg,beta_hi_deg,n_before,pr_before")
    assert len(csv_text.splitlines()) == 1 + 6 and "| pr_after |" in md
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000
    # same config and seed -> byte-identical unit
    root2 = tmp_path / "root2"
    run_stages_for_test(root2, cfg, stages=["scenes.simulate", "dataset.balance"], plugins=(FIXTURE,))
    def digest(r):
        d = open_store(r).unit_dir("dataset.balance", "coarse.train")
        return hashlib.sha256(b"".join(p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file())).hexdigest()
    assert digest(root) == digest(root2)


def test_checker_accepts_views_and_catches_bad_selections(tmp_path):
    from homegrasp.pipeline.check import check_path
    from homegrasp.pipeline.io.balance import write_report, write_selection
    from homegrasp.stages.dataset.balancing import check_selection

    cfg = load_config("tiny", overrides={"balance": {"beta_bin_deg": 30, "phi_bin_deg": 90, "min_cell_records": 3}})
    root = tmp_path / "root"
    run_stages_for_test(root, cfg, stages=["scenes.simulate", "dataset.balance"], plugins=(FIXTURE,))
    result = check_path(root, REGISTRY)
    assert result.units >= 3
    assert [v for v in result.violations if "dataset.balance" in v.path] == []
    unit = open_store(root).unit_dir("dataset.balance", "default.train")
    cols, attrs = read_selection(unit)
    assert check_path(unit, REGISTRY).violations == []
    csv_text, md, png = read_report(unit)

    def bad_view(name, shard, image_row, grasp_row, n):
        d = root / "dataset.balance" / name
        write_selection(d, shard, image_row, grasp_row, attrs.model_copy(update={"n_records_after": n}))
        write_report(d, csv_text, md, png)
        return [m for _, _, m in check_selection(d, read_selection(d)[0])]

    dup = np.r_[0, np.arange(len(cols["shard"]))]
    msgs = bad_view("dup.train", cols["shard"][dup], cols["image_row"][dup], cols["grasp_row"][dup], len(dup))
    assert any("duplicated" in m for m in msgs)
    far = cols["grasp_row"].copy()
    far[-1] = 10**6
    msgs = bad_view("far.train", cols["shard"], cols["image_row"], far, len(far))
    assert any("beyond shard" in m for m in msgs)
    wrong = cols["image_row"].copy()
    wrong[0] = (wrong[0] + 1) % 4
    msgs = bad_view("img.train", cols["shard"], wrong, cols["grasp_row"], len(wrong))
    assert any("image_row does not hold grasp_row" in m for m in msgs)


def test_two_views_coexist(tmp_path):
    from homegrasp.training.loader import GraspDataset

    root = tmp_path / "root"
    base = {"beta_bin_deg": 30, "phi_bin_deg": 90, "min_cell_records": 3}
    for name, extra in (("pr19", {}), ("raw", {"adjust_positivity": False, "uniform_phi_beta": False,
                                            "drop_psi_ge_90": False})):
        cfg = load_config("tiny", overrides={"balance": {**base, "name": name, **extra}})
        run_stages_for_test(root, cfg, stages=["scenes.simulate", "dataset.balance"], plugins=(FIXTURE,))
    store = open_store(root)
    assert store.committed_keys("dataset.balance") == ["pr19.train", "raw.train"]
    _, raw = read_selection(store.unit_dir("dataset.balance", "raw.train"))
    _, pr19 = read_selection(store.unit_dir("dataset.balance", "pr19.train"))
    assert raw.n_records_after == raw.n_records_before == 480 > pr19.n_records_after
    assert len(GraspDataset(str(root), "train", view="vgqcnn", balanced="raw")) == 480
