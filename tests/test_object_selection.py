"""Complexity-balanced object selection (thesis §5.2.1) and grasp difficulty in the selection record."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from typer.testing import CliRunner

from homegrasp.cli.objects import app as objects_app
from homegrasp.pipeline.io.selection import read_selection
from homegrasp.pipeline.store import open_store
from homegrasp.schemas.config import ConfigError, load_config
from homegrasp.stages.objects.object_metrics import grasp_difficulty, select_by_complexity
from homegrasp.stages.scenes.scene_simulation import split_inputs
from homegrasp.stages.scenes.simulate_stage import selected_inputs

from stage_runs import committed_inputs, run_stages_for_test


@dataclass(frozen=True)
class C:
    id: str
    set: str
    complexity: int
    difficulty: float | None = 50.0


def _pool() -> list[C]:
    out = [C(f"a{i:02d}", "A", i % 4) for i in range(12)]          # set A: values 0..3, 3 each
    out += [C(f"b{i:02d}", "B", v) for i, v in enumerate([3, 3, 3, 3, 4, 4, 5, 5, 5, 6])]
    out += [C("a-nograsp", "A", 0, None), C("c00", "C", 0)]
    return out


def test_levels_filled_from_the_first_tier_and_topped_up_from_the_next():
    got = select_by_complexity(_pool(), 4, (0, 6), [["A"], ["B"]], np.random.default_rng(0))
    per = {v: [c for c in got if c.complexity == v] for v in range(7)}
    assert [len(per[v]) for v in range(7)] == [3, 3, 3, 4, 2, 3, 1]
    assert {c.set for c in per[3]} == {"A", "B"} and sum(c.set == "B" for c in per[3]) == 1   # top-up of 1
    assert all(c.set == "A" for v in (0, 1, 2) for c in per[v])
    ids = {c.id for c in got}
    assert "a-nograsp" not in ids          # no grasp, no difficulty: never drawn
    assert "c00" not in ids                # set C is in no tier


def test_selection_is_seeded_and_independent_of_input_order():
    pool = _pool()
    a = select_by_complexity(pool, 2, (0, 7), [["A", "B"]], np.random.default_rng(4))
    b = select_by_complexity(list(reversed(pool)), 2, (0, 7), [["A", "B"]], np.random.default_rng(4))
    c = [select_by_complexity(pool, 2, (0, 7), [["A", "B"]], np.random.default_rng(s)) for s in range(8)]
    assert [x.id for x in a] == [x.id for x in b]
    assert len({tuple(x.id for x in sel) for sel in c}) > 1
    assert [x.complexity for x in a] == sorted(x.complexity for x in a)


def test_difficulty_has_the_thesis_orientation():
    easy, hard = np.full(50, 0.9), np.full(50, 0.1)
    assert grasp_difficulty(easy) < grasp_difficulty(hard)        # larger = harder (100 - EGAD)
    assert grasp_difficulty(np.linspace(0, 1, 101)) == pytest.approx(25.0)


def test_fill_from_must_name_configured_sets():
    with pytest.raises(ConfigError, match="fill_from names sets not in objects.sets"):
        load_config("default", overrides={"objects": {"select": {"fill_from": ["ycb"]}}})
    with pytest.raises(ConfigError, match="levels"):
        load_config("default", overrides={"objects": {"select": {"levels": [3, 9]}}})


def test_select_stage_records_the_draw_and_scenes_see_only_the_selection(tmp_path):
    # hulls as the decomposition profile gives them (the bound's refinement has tests of its own)
    over = {"objects": {"sets": ["blocks", "tabletop-household"], "max_per_set": 3, "coacd_refine": [],
                        "select": {"per_complexity": 1, "fill_from": ["blocks", "tabletop-household"]}},
            "grasps": {"target_count": 20},
            "scenes": {"render": {"width": 160, "height": 120, "fx": 155.1, "fy": 155.2, "cx": 82.8, "cy": 58.8}},
            "tabletop": {"images_per_pose": 1, "max_stable_poses": 1}, "run": {"split": "all"}}
    cfg = load_config("gpnet-tabletop", overrides=over)
    root = tmp_path / "root"
    run_stages_for_test(root, cfg, stages=["objects.prepare", "objects.grasps", "objects.select", "scenes.simulate"])
    store = open_store(root)
    sel = read_selection(store.unit_dir("objects.select", "selection"))
    assert len(sel.candidates) == len(store.committed_keys("objects.prepare")) == 6
    chosen = sel.selected_ids()
    assert 0 < len(chosen) < 6
    assert sum(sel.selected_per_value.values()) == len(chosen)
    assert all(v <= 1 for v in sel.selected_per_value.values())
    for c in sel.candidates:
        assert (c.difficulty is None) == (c.n_grasps == 0)
    # tabletop units exist for the selected objects only; the others are rejected with the reason
    shards = store.committed_keys("scenes.simulate")
    assert {k.partition("-")[2].removesuffix("-p00") for k in shards} == chosen   # one unit per object: 1 pose
    fails = list((root / "_homegrasp" / "failures" / "scenes.simulate").glob("*.json"))
    assert len(fails) == 6 - len(chosen) and all("not drawn by objects.select" in f.read_text() for f in fails)
    # Fig. 5.4: complexity x difficulty of the root, from the selection record
    out = tmp_path / "fig.png"
    res = CliRunner().invoke(objects_app, ["stats", str(root), "-o", str(out), "--selected-only"])
    assert res.exit_code == 0, res.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = [r for r in res.output.splitlines() if r.startswith("| ") and r[2].isdigit()]
    assert sum(int(r.split("|")[2]) for r in rows) == len(chosen)
    # the domestic scene stage's inputs, filtered the same way
    inputs = committed_inputs(root, cfg, "scenes.simulate")
    for split in ("train", "val", "test"):
        seen = {o.object_id for o in split_inputs(selected_inputs(inputs, chosen), split).objects}
        assert seen <= chosen
        assert seen == {c.id for c in sel.candidates if c.selected and c.split == split}
