"""``homegrasp evaluate`` / ``evaluate-report`` end to end: a small real evaluation per setup, the
same results with 1 or 2 workers (in-process CLI), and a killed evaluation (a subprocess) that resumes
to the same results."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from homegrasp.pipeline.io.evaluation import read_eval_reports
from homegrasp.stages.evaluation.proposers.base import proposer_slug

from conftest import REPO, hg_command, hg_env, invoke_cli, root_digest

pytestmark = pytest.mark.slow
PLUGIN = REPO / "tests" / "eval_proposers.py"

OBJECTS = ["--set", "objects.sets=[pybullet-household]", "--set", "objects.max_per_set=3",
           "--set", "grasps.target_count=30", "--set", "evaluation.object_split=all"]
TABLETOP = ["--preset", "tiny", *OBJECTS, "--set", "evaluation.setup=tabletop", "--set", "furniture.n_tables=0",
            "--set", "furniture.n_shelves=0", "--scenes", "2", "--set", "evaluation.objects_per_scene=[1,3]"]
DOMESTIC = ["--preset", "tiny", *OBJECTS, "--set", "evaluation.setup=domestic", "--set", "furniture.n_tables=2",
            "--set", "furniture.n_shelves=1", "--set", "evaluation.furniture_split=all",
            "--set", "scenes.drop.max_objects=3", "--scenes", "3"]


def _trial_files(root: Path) -> dict[str, str]:
    return {p.parent.name: p.read_text() for p in sorted((root / "evaluation.trials").glob("*/trials.json"))}


def _untimed(node):
    if isinstance(node, dict):
        return {k: _untimed(v) for k, v in node.items() if not k.startswith("cpu_s")}
    return [_untimed(v) for v in node] if isinstance(node, list) else node


def test_tabletop_evaluation_report_and_worker_count(tmp_path):
    one, two = tmp_path / "one", tmp_path / "two"
    out = invoke_cli("evaluate", "--out", str(two), *TABLETOP, "--proposer", "oracle", "--workers", "2").stdout
    assert "oracle (tabletop, 2 scenes" in out and "GSR" in out
    invoke_cli("evaluate", "--out", str(one), *TABLETOP, "--proposer", "oracle", "--workers", "1")
    assert root_digest(one) == root_digest(two)
    assert _trial_files(one) == _trial_files(two) and len(_trial_files(one)) == 2
    # the same report, apart from the measured CPU seconds
    assert _untimed(json.loads((one / "report" / "report.json").read_text())) == \
        _untimed(json.loads((two / "report" / "report.json").read_text()))
    # a second proposer (a plugin file) on the same scenes; the report then compares both
    invoke_cli("evaluate", "--out", str(one), *TABLETOP, "--proposer", f"{PLUGIN}:nothing", "--workers", "2")
    rep_dir = tmp_path / "rep"
    out = invoke_cli("evaluate-report", str(one), "-o", str(rep_dir)).stdout
    reports = read_eval_reports(rep_dir)
    other = proposer_slug(f"{PLUGIN}:nothing")
    assert set(reports) == {"oracle", other}
    assert {s.scene_id for s in reports["oracle"].per_scene} == {s.scene_id for s in reports[other].per_scene}
    assert reports[other].overall.stop_reasons == {"nothing_proposed": 2} and reports[other].overall.attempts == 0
    assert set(reports["oracle"].by_group) == {"n=1", "n=3"}
    # every object has a shape complexity (objects.prepare) and a grasp difficulty (objects.grasps)
    assert reports["oracle"].egad_grid and all(o.difficulty is not None for o in reports["oracle"].per_object)
    for name in ("summary.csv", "per_scene.oracle.csv", f"per_object.{other}.csv", "metrics.png",
                 "egad_grid.oracle.png"):
        assert (rep_dir / name).stat().st_size > 0, name
    assert (rep_dir / "metrics.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = (rep_dir / "summary.csv").read_text().splitlines()
    assert summary[0].startswith("proposer,group,scenes") and len(summary) == 1 + 2 * 3
    # the oracle executes grasps the tester already found successful
    assert reports["oracle"].overall.gsr.value == 1.0


def test_domestic_evaluation_resumes_after_sigkill_with_the_same_results(tmp_path):
    reference = tmp_path / "reference"
    invoke_cli("evaluate", "--out", str(reference), *DOMESTIC, "--proposer", "oracle", "--workers", "2")
    ref = _trial_files(reference)
    assert len(ref) == 3
    logs = [json.loads(t) for t in ref.values()]
    assert all(log["setup"] == "domestic" for log in logs)
    assert any(a["outcome"] is not None for log in logs for a in log["attempts"])

    killed = tmp_path / "killed"
    args = ["evaluate", "--out", str(killed), *DOMESTIC, "--proposer", "oracle", "--workers", "2"]
    proc = subprocess.Popen(hg_command(*args), cwd=REPO, env=hg_env(tmp_path), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    done = killed / "_homegrasp" / "done" / "evaluation.trials"
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None and len(list(done.glob("*.json"))) < 1:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    interrupted = len(list(done.glob("*.json"))) < 3
    invoke_cli(*args)  # the resumed run, in-process
    assert _trial_files(killed) == ref
    assert root_digest(killed) == root_digest(reference)
    assert interrupted, "the kill landed after the evaluation had finished: the test would prove nothing"
