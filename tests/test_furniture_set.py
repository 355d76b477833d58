"""The committed default furniture set: thesis statistics, determinism, preview/stats commands."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from homegrasp.cli.furniture import app
from homegrasp.furniture_annotations.regenerate import procedural_annotation_texts
from homegrasp.pipeline.io.furniture import read_annotations
from homegrasp.schemas.config import load_config
from homegrasp.stages.furniture.furniture_figures import unit_statistics

ROOT = Path(__file__).resolve().parents[1] / "furniture_annotations"


def test_statistics_in_thesis_ranges():
    anns = read_annotations(ROOT)
    tables = [a for a in anns if a.category == "table"]
    shelves = [a for a in anns if a.category == "shelf"]
    assert len(tables) == 50 and len(shelves) == 50
    th = np.array([w.height for a in tables for w in a.workspaces])
    sh = np.array([w.height for a in shelves for w in a.workspaces])
    assert th.min() >= 0.061 and th.max() <= 1.07 and abs(th.mean() - 0.63) < 0.05
    assert sh.min() >= 0.01 and sh.max() <= 2.18 and abs(sh.mean() - 0.84) < 0.06
    tn = [len(a.workspaces) for a in tables]
    sn = [len(a.workspaces) for a in shelves]
    assert np.median(tn) == 1 and max(tn) <= 7
    assert 5 <= np.median(sn) <= 7 and min(sn) >= 2 and max(sn) <= 20
    lv = [a.lv for a in anns]
    assert min(lv) < 0.1 and max(lv) > 5.0
    assert all(a.height <= 2.2 for a in anns)
    for group in (tables, shelves):
        splits = [a.split for a in group]
        assert (splits.count("train"), splits.count("val"), splits.count("test")) == (35, 8, 7)
    rows = unit_statistics(anns)
    assert 5.0 <= np.median(np.concatenate([r["_obj"] for r in rows])) <= 7.0
    assert 85.0 <= np.median(np.concatenate([r["_img"] for r in rows])) <= 115.0


@pytest.mark.slow
def test_committed_annotations_regenerate_identically():
    texts = procedural_annotation_texts(load_config("domestic"))
    committed = {p.stem: p.read_text() for p in ROOT.glob("*.json")}
    assert sorted(texts) == sorted(committed)
    assert [k for k in texts if texts[k] != committed[k]] == []


@pytest.mark.slow
def test_preview_and_stats_commands(tmp_path):
    runner = CliRunner()
    res = runner.invoke(app, ["preview", "table-001", "-o", str(tmp_path / "p.png")])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "p.png").stat().st_size > 10_000
    assert (tmp_path / "p.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    res = runner.invoke(app, ["stats", "-o", str(tmp_path / "s")])
    assert res.exit_code == 0, res.output
    for name in ("fig5_6_furniture.png", "fig5_7_object_density.png", "fig5_9_image_density.png"):
        assert (tmp_path / "s" / name).stat().st_size > 10_000
    assert len((tmp_path / "s" / "furniture_stats.csv").read_text().splitlines()) == 101
    assert "| shelf | 50 |" in (tmp_path / "s" / "furniture_stats.md").read_text()
    assert runner.invoke(app, ["preview", "nope-1", "-o", str(tmp_path / "x.png")]).exit_code != 0
