"""bench/label_stats.py: the β lattice numbers of issue 9 (item 6) and the thesis statistics."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("label_stats", REPO / "bench" / "label_stats.py")
ls = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ls)


def test_lattice_share_smooth_vs_quantised():
    rng = np.random.Generator(np.random.PCG64(0))
    smooth = rng.uniform(0.0, 180.0, 20000)
    assert abs(ls.lattice_share(smooth, 1.0) - 2 / 30) < 0.006
    quantised = 30.0 * rng.integers(0, 6, 5000) + rng.normal(0.0, 0.3, 5000)
    assert ls.lattice_share(quantised, 1.0) > 0.99
    assert np.isnan(ls.lattice_share(np.zeros(0)))


def test_neighbour_ratios_only_qualifying_bins_below_90():
    beta = np.concatenate([np.full(400, 62.0), np.full(400, 67.0), np.full(100, 72.0), np.full(400, 97.0),
                           np.full(400, 102.0)])
    success = np.concatenate([np.arange(400) < 356, np.arange(400) < 32,      # 0.89 vs 0.08: an 11x jump
                              np.ones(100, bool), np.arange(400) < 200, np.arange(400) < 20])
    bins = ls.beta_bins(beta, success)
    assert [b["n"] for b in bins if b["n"]] == [400, 400, 100, 400, 400]
    pairs = ls.neighbour_ratios(bins, 90.0, 200, 0.05)
    assert len(pairs) == 1 and pairs[0]["bins_deg"] == [60.0, 65.0]   # 70-75 has < 200 records; 95+ is above 90
    assert np.isclose(pairs[0]["ratio"], 0.89 / 0.08)
    assert ls.neighbour_ratios(bins, 90.0, 200, 0.1) == []            # 0.08 < min rate


@pytest.mark.slow
def test_label_stats_on_a_real_dataset(tiny_dataset, tmp_path):
    from homegrasp.stages.dataset.dataset_stats import compute_stats

    out = tmp_path / "ls.json"
    assert ls.main([str(tiny_dataset), "--out", str(out)]) == 0
    r = json.loads(out.read_text())
    st = compute_stats(tiny_dataset)
    assert r["records"] == sum(s["grasps"] for s in st["splits"].values()) > 0
    assert r["positives"] == sum(s["positives"] for s in st["splits"].values())
    assert sum(b["n"] for b in r["beta_bins"]) == r["records"]
    assert abs(sum(r["outcome_shares"].values()) - 1.0) < 1e-9
    assert r["images_per_m3_median"] > 0 and r["objects_per_m2_median"] > 0
    # No dataset: a clear skip, not a crash.
    assert ls.main([str(tmp_path / "absent"), "--out", str(tmp_path / "skip.json")]) == 0
    assert "skipped" in json.loads((tmp_path / "skip.json").read_text())
