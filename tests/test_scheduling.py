"""Scheduling for the makespan (issue 21, item 4; ``pipeline.scheduling``): units are dispatched
largest first, from recorded costs of earlier runs and the stage's own estimate; one local pool
serves every stage of a run; the bytes do not depend on the order."""

from __future__ import annotations

import json

import pytest

from homegrasp.pipeline.scheduling import largest_first, makespan
from homegrasp.pipeline.store import LocalStore
from homegrasp.schemas.config import load_config

from conftest import TOY_PLUGIN, TOY_STAGES, environ_set
from stage_runs import committed_inputs, run_stages_for_test


def test_largest_first_from_estimates_recorded_costs_and_neither():
    keys = ["a", "b", "c", "d"]
    est = largest_first(keys, {"a": 1.0, "b": 5.0, "c": 5.0, "d": 2.0}, {})
    assert (est.keys, est.basis) == (["b", "c", "d", "a"], "estimate")  # ties keep the listing order
    rec = largest_first(keys, {}, {"a": 3.0, "c": 9.0})
    assert rec.keys == ["c", "b", "d", "a"] and rec.costs["b"] == rec.costs["d"] == 6.0  # unknown: the mean
    # Both: recorded seconds where known, the estimate scaled to seconds by the units with both.
    both = largest_first(keys, {"a": 1.0, "b": 4.0, "c": 2.0, "d": 3.0}, {"a": 10.0, "c": 2.0})
    assert both.basis == "estimate+recorded" and both.costs["b"] == 4.0 * 12.0 / 3.0
    assert both.keys == ["b", "d", "a", "c"]
    none = largest_first(keys, {}, {})
    assert (none.keys, none.basis, none.head()) == (keys, "listing", [])


def test_the_makespan_of_an_order():
    # One big unit last leaves the other worker idle; largest first packs them.
    costs = {"big": 6.0, **{f"s{i}": 1.0 for i in range(6)}}
    listed = [*(f"s{i}" for i in range(6)), "big"]
    assert makespan([costs[k] for k in listed], 2) == 9.0
    lpt = largest_first(listed, costs, {})
    assert lpt.keys[0] == "big" and makespan([costs[k] for k in lpt.keys], 2) == 6.0


def _unit_events(root) -> list[dict]:
    (log,) = (root / "_homegrasp" / "logs").glob("*.jsonl")
    return [json.loads(line) for line in log.read_text().splitlines()]


def test_the_engine_dispatches_largest_first_and_one_pool_serves_every_stage(tmp_path):
    """toy.sums has an estimate (tests/engine_stages.py): in process, units complete in the
    planned order, logged as the stage's schedule; on 2 pool workers the same processes run
    both stages (one pool per run) and the digest is the in-process one."""
    cfg = load_config("tiny")
    digests = {}
    with environ_set(HOMEGRASP_TOY_UNITS="6"):
        for workers in (1, 2):
            root = tmp_path / f"w{workers}"
            report = run_stages_for_test(root, cfg, stages=TOY_STAGES.split(","), workers=workers,
                                         plugins=(str(TOY_PLUGIN),))
            assert report.failed == 0 and report.ran == 13
            digests[workers] = LocalStore(root).dataset_digest()
            events = _unit_events(root)
            (sched,) = [e for e in events if e["event"] == "schedule" and e["stage"] == "toy.sums"]
            assert sched["basis"] == "estimate"
            assert [k for k, _ in sched["head"]] == ["u002", "u005", "u001", "u004", "u000", "u003"]
            (numbers,) = [e for e in events if e["event"] == "schedule" and e["stage"] == "toy.numbers"]
            assert numbers["basis"] == "listing" and numbers["head"] == []  # no estimate, no records
            if workers == 1:
                ran = [e["key"] for e in events if e["event"] == "unit" and e["stage"] == "toy.sums"]
                assert ran == [k for k, _ in sched["head"]]
            else:
                store = LocalStore(root)
                pids = {s: {r.pid for r in store.done_records(s).values()} for s in TOY_STAGES.split(",")}
                assert len(set().union(*pids.values())) <= 2  # a pool per stage would be up to 6 processes
    assert digests[1] == digests[2]


@pytest.mark.slow
def test_the_scene_estimate_draws_the_furniture_and_objects_the_scenes_were_built_on(tiny_dataset):
    """``scenes.simulate``'s estimate (objects × images of each scene) replays the first draws of
    the scenes' own generators: the furniture and the number of objects requested it draws are
    those the committed shards record (a scene's first draw), and every unit gets a positive cost."""
    from homegrasp.pipeline.io.shards import open_shard, read_shard_attrs
    from homegrasp.stages.scenes import scene_simulation, simulate_stage

    cfg = load_config("tiny")
    store = LocalStore(tiny_dataset)
    inputs = committed_inputs(tiny_dataset, cfg, "scenes.simulate")
    keys = store.committed_keys("scenes.simulate")
    assert keys
    for key in keys:
        scenes = read_shard_attrs(open_shard(store.unit_dir("scenes.simulate", key))).scenes
        recorded = [(s.furniture_id, s.redraws[0].n_objects_requested if s.redraws else s.n_objects_requested)
                    for s in scenes]
        assert [(a.id, n) for a, n in scene_simulation.unit_draws(cfg, key, inputs)] == recorded
        assert simulate_stage.unit_cost(cfg, key, inputs) > 0
