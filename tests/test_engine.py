"""Engine behaviour on small stages of its own (tests/engine_stages.py), through the real CLI: in-process
(typer's CliRunner) where nothing is killed, in a subprocess where a run is killed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from homegrasp.pipeline.seeding import unit_entropy, unit_rng
from homegrasp.pipeline.store import LocalStore, LockHeld, open_store

from conftest import REPO, TOY_PLUGIN, hg_command, hg_env, invoke_cli, root_digest, toy_run_args


def test_seed_derivation_is_stable_and_distinct():
    a, _ = unit_rng(0, "objects.prepare", "blocks--cube")
    b, _ = unit_rng(0, "objects.prepare", "blocks--cube")
    c, _ = unit_rng(0, "objects.prepare", "blocks--cuboid")
    d, _ = unit_rng(1, "objects.prepare", "blocks--cube")
    x = a.random(4)
    assert np.array_equal(x, b.random(4))
    assert not np.array_equal(x, c.random(4)) and not np.array_equal(x, d.random(4))
    # Fixed words: a change in derivation would silently change every dataset.
    assert unit_entropy(7, "s", "k")[:2] == (7, 0)


@pytest.mark.slow
def test_rerun_is_a_noop_and_says_so(tmp_path):
    root = tmp_path / "root"
    first = invoke_cli(*toy_run_args(root, "--workers", "1"))
    assert "13 units ran, 0 failed" in first.stdout
    t0 = time.perf_counter()
    second = invoke_cli(*toy_run_args(root, "--workers", "1"))
    assert "nothing to do" in second.stdout
    assert "0 units ran" in second.stdout
    assert time.perf_counter() - t0 < 20


@pytest.mark.slow
def test_determinism_across_worker_counts(tmp_path):
    r1, r2 = tmp_path / "w1", tmp_path / "w2"
    invoke_cli(*toy_run_args(r1, "--workers", "1"))
    invoke_cli(*toy_run_args(r2, "--workers", "2"))
    assert root_digest(r1) == root_digest(r2)
    r3 = tmp_path / "seed1"
    invoke_cli(*toy_run_args(r3, "--workers", "1", "--seed", "1"))
    assert root_digest(r3) != root_digest(r1)


@pytest.mark.slow
def test_config_change_invalidates_exactly_dependent_stages(tmp_path):
    root = tmp_path / "root"
    invoke_cli(*toy_run_args(root, "--workers", "1"))
    # toy.sums depends on the `objects` section; toy.numbers does not.
    out = invoke_cli(*toy_run_args(root, "--workers", "1", "--set", "objects.max_extent_m=2.0")).stdout
    assert "toy.numbers" in out and "6 already done, 0 ran" in out.split("toy.numbers")[-1].splitlines()[0]
    assert "0 already done, 6 ran" in out.split("toy.sums")[-1].splitlines()[0]
    assert "0 already done, 1 ran" in out.split("toy.total")[-1].splitlines()[0]
    # toy.numbers depends on `grasps`: everything downstream follows.
    out = invoke_cli(*toy_run_args(root, "--workers", "1", "--set", "grasps.target_count=7")).stdout
    assert "0 already done, 6 ran" in out.split("toy.numbers")[-1].splitlines()[0]


@pytest.mark.slow
def test_failures_are_recorded_and_the_run_goes_on(tmp_path, monkeypatch):
    root = tmp_path / "root"
    with monkeypatch.context() as env:
        env.setenv("HOMEGRASP_TOY_FAIL", "u001")
        env.setenv("HOMEGRASP_TOY_REJECT", "u002")
        invoke_cli(*toy_run_args(root, "--workers", "1"), code=1)
    store = open_store(root)
    assert store.committed_keys("toy.numbers") == ["u000", "u003", "u004", "u005"]
    fails = store.failures("toy.numbers")
    assert fails["u001"].kind == "error" and fails["u001"].attempts == 3
    assert fails["u001"].exception_type == "RuntimeError" and "on purpose" in fails["u001"].message
    assert fails["u001"].traceback_digest
    assert fails["u002"].kind == "rejected" and fails["u002"].attempts == 1
    status = invoke_cli("status", str(root), "--stage-plugin", str(TOY_PLUGIN), code=1)
    assert "u002: [rejected] UnitRejected: toy unit u002 rejected on purpose" in status.stdout
    # Fixed input: the next run completes the failed units and clears their records.
    invoke_cli(*toy_run_args(root, "--workers", "1"))
    assert store.failures("toy.numbers") == {}
    assert len(store.committed_keys("toy.numbers")) == 6


@pytest.mark.slow
def test_invalid_config_names_the_field(tmp_path):
    proc = invoke_cli("run", "--preset", "tiny", "--out", str(tmp_path / "r"), "--set", "scenes.render.renderer=vulkan",
                      code=2)
    assert "scenes.render.renderer" in proc.stderr and "'tiny'" in proc.stderr and "'egl'" in proc.stderr
    proc = invoke_cli("run", "--preset", "tiny", "--out", str(tmp_path / "r"), "--set", "scenes.renderr=1", code=2)
    assert "scenes.renderr" in proc.stderr
    assert not (tmp_path / "r").exists()


def test_lock_blocks_a_second_writer_and_stale_locks_are_taken_over(tmp_path):
    store = LocalStore(tmp_path / "root")
    lock = store.lock("run-a", stale_after_s=60, heartbeat_s=0.2)
    lock.acquire()
    try:
        with pytest.raises(LockHeld, match="run-a"):
            store.lock("run-b").acquire()
    finally:
        lock.release()
    # A lock left by a dead process on this host is stale at once.
    dead = subprocess.Popen(["true"])
    dead.wait()
    (store.meta / "lock.json").write_text(json.dumps({"run_id": "run-dead", "host": os.uname().nodename,
                                                       "pid": dead.pid, "started": 0.0, "heartbeat": time.time()}))
    taker = store.lock("run-c")
    taker.acquire()
    assert taker.took_over_from is not None and taker.took_over_from.run_id == "run-dead"
    taker.release()
    assert not (store.meta / "lock.json").exists()


def _kill_run_after(tmp_path: Path, root: Path, commits: int) -> None:
    """Start a 10-unit toy run on 2 pool workers and SIGKILL it (the driver and its workers, like a
    machine dying) as soon as ``commits`` toy.numbers units are committed."""
    proc = subprocess.Popen(hg_command(*toy_run_args(root, "--workers", "2")), cwd=REPO,
                            env=hg_env(tmp_path, HOMEGRASP_TOY_DELAY_S="0.3", HOMEGRASP_TOY_UNITS="10"),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    done = root / "_homegrasp" / "done" / "toy.numbers"
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None and len(list(done.glob("*.json"))) < commits:
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()


@pytest.mark.slow
def test_sigkill_and_resume_gives_the_same_digest(tmp_path, toy_digest, monkeypatch):
    """Killed early (after 2 of 10 units) and late (after 7), each run resumes to the digest of
    an uninterrupted run, with no temporary files left."""
    expected = toy_digest(10)
    for i, commits in enumerate((2, 7)):
        root = tmp_path / f"killed{i}"
        _kill_run_after(tmp_path, root, commits)
        committed = len(open_store(root).committed_keys("toy.numbers"))
        assert commits <= committed < 10, f"the kill after {commits} commits found {committed} committed"
        with monkeypatch.context() as env:  # the resumed run (in-process) sees what the killed one saw
            env.setenv("HOMEGRASP_TOY_DELAY_S", "0.3")
            env.setenv("HOMEGRASP_TOY_UNITS", "10")
            invoke_cli(*toy_run_args(root, "--workers", "2"))
        assert root_digest(root) == expected
        assert not any((root / "toy.numbers" / ".tmp").glob("*"))


def test_a_stage_must_not_use_the_global_numpy_rng(monkeypatch, tmp_path):
    """Run the toy stages in-process with numpy's module-level RNG functions booby-trapped."""
    from homegrasp.schemas.config import load_config

    from stage_runs import run_stages_for_test

    def trap(*a, **k):
        raise AssertionError("a stage used the global numpy RNG")

    for name in ("rand", "randn", "random", "randint", "normal", "uniform", "choice", "shuffle", "permutation",
                 "seed", "poisson"):
        monkeypatch.setattr(np.random, name, trap)
    report = run_stages_for_test(tmp_path / "root", load_config("tiny"), stages=["toy.numbers", "toy.sums"],
                                 plugins=(str(TOY_PLUGIN),))
    assert report.failed == 0 and report.ran == 12


def test_no_global_rng_calls_in_the_code():
    """Static guard: only Generator/SeedSequence/PCG64 may be touched in numpy.random."""
    import re

    allowed = {"Generator", "SeedSequence", "PCG64", "default_rng"}
    bad = []
    for folder in ("pipeline", "stages", "schemas", "training", "object_sets", "bench"):
        for path in (REPO / folder).rglob("*.py"):
            text = path.read_text()
            for m in re.finditer(r"np\.random\.([A-Za-z_0-9]+)", text):
                if m.group(1) not in allowed:
                    bad.append(f"{path.relative_to(REPO)}: np.random.{m.group(1)}")
            for _m in re.finditer(r"np\.random\.default_rng\(\s*\)", text):
                bad.append(f"{path.relative_to(REPO)}: unseeded default_rng()")
            if re.search(r"^\s*import random\b|^\s*from random import", text, re.M):
                bad.append(f"{path.relative_to(REPO)}: imports the random module")
    assert not bad, bad


@pytest.mark.slow
def test_a_killed_pool_worker_is_replaced_and_its_units_rerun(tmp_path, toy_digest, monkeypatch):
    markers = tmp_path / "markers"
    markers.mkdir()
    root = tmp_path / "crashy"
    # The driver runs in this process; the pool workers it spawns SIGKILL themselves once.
    monkeypatch.setenv("HOMEGRASP_TOY_CRASH", "u002,u004")
    monkeypatch.setenv("HOMEGRASP_TOY_CRASH_ONCE_DIR", str(markers))
    out = invoke_cli(*toy_run_args(root, "--workers", "2")).stdout
    assert sorted(p.name for p in markers.iterdir()) == ["u002.crashed", "u004.crashed"]
    assert "13 units ran, 0 failed" in out
    assert root_digest(root) == toy_digest(6)


def test_unit_listing_fields_do_not_invalidate_existing_units(tmp_path):
    """More scenes (or another object set) must not re-run the scenes/objects already made."""
    from homegrasp.pipeline.engine import Planner
    from homegrasp.registry import REGISTRY
    from homegrasp.schemas.config import load_config

    store = open_store(tmp_path / "empty")
    small = load_config("tiny")
    more = load_config("tiny", overrides={"scenes": {"scenes_per_split": {"train": 5}},
                                          "objects": {"max_per_set": 6}})
    a = Planner(small, store, REGISTRY).plan("scenes.simulate").expected
    b = Planner(more, store, REGISTRY).plan("scenes.simulate").expected
    assert set(a) < set(b) and all(a[k] == b[k] for k in a)
    pa = Planner(small, store, REGISTRY).plan("objects.prepare").expected
    pb = Planner(more, store, REGISTRY).plan("objects.prepare").expected
    assert set(pa) < set(pb) and all(pa[k] == pb[k] for k in pa)
    changed = load_config("tiny", overrides={"scenes": {"drop": {"scale_max": 1.1}}})
    c = Planner(changed, store, REGISTRY).plan("scenes.simulate").expected
    assert all(a[k] != c[k] for k in a)
