"""The core commands (run, run --dry-run, status, check, digest, layout, config show) in-process
through typer's ``CliRunner``, on the toy stages of ``engine_stages.py`` (no physics); the same
commands end to end in a subprocess are in test_engine.py, test_dataset_cli.py and test_makefile.py."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
import typer.main
import yaml
from typer.testing import CliRunner

from homegrasp.cli.app import app

from conftest import TOY_PLUGIN, TOY_STAGES, hg
from shard_fixtures import build_valid_root


@pytest.fixture
def cli(tmp_path, monkeypatch):
    monkeypatch.setenv("HOMEGRASP_CACHE", str(tmp_path / "cache"))

    def invoke(*args: str, code: int = 0):
        res = CliRunner().invoke(app, list(args))
        assert res.exit_code == code, f"homegrasp {' '.join(args)} -> {res.exit_code}\n{res.output}\n{res.exception!r}"
        return res.output

    return invoke


def toy(root: Path, *more: str) -> list[str]:
    return ["run", "--preset", "tiny", "--out", str(root), "--stages", TOY_STAGES, "--stage-plugin", str(TOY_PLUGIN),
            "--workers", "1", *more]


def plan_lines(out: str) -> dict[str, str]:
    """unit path -> "action: reason" from a dry-run listing."""
    lines = {}
    for line in out.splitlines():
        words = line.split(None, 2)
        if len(words) == 3 and words[0] in ("run", "redo", "retry", "skip") and "/" in words[1]:
            lines[words[1].rstrip(":")] = f"{words[0]}: {words[2]}"
    return lines


def snapshot(root: Path) -> dict[str, str]:
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
            for p in sorted(root.rglob("*"))}


def test_dry_run_on_a_fresh_root_lists_every_unit_and_writes_nothing(cli, tmp_path):
    root = tmp_path / "fresh" / "root"
    out = cli(*toy(root, "--dry-run"))
    assert not (tmp_path / "fresh").exists() and not (tmp_path / "cache").exists()
    plan = plan_lines(out)
    assert len(plan) == 6 + 6 + 1 and set(plan.values()) == {"run: not committed"}
    assert "toy.numbers/u000" in plan and "toy.total/all" in plan
    assert out.splitlines()[-1] == "plan: 13 units to run"


def test_dry_run_after_a_run_and_after_a_config_change(cli, tmp_path):
    root = tmp_path / "root"
    cli(*toy(root))
    before = snapshot(root)
    out = cli(*toy(root, "--dry-run"))
    assert plan_lines(out) == {} and "nothing to do" in out.splitlines()[-1]
    assert "6 units: 0 run, 0 redo, 0 retry, 6 skip" in out
    # toy.sums fingerprints the `objects` section: it and toy.total (which reads it) are redone,
    # toy.numbers (`grasps`) is not.
    out = cli(*toy(root, "--dry-run", "--set", "objects.max_extent_m=0.31"))
    plan = plan_lines(out)
    assert set(plan) == {f"toy.sums/u{i:03d}" for i in range(6)} | {"toy.total/all"}
    assert all(v.startswith("redo: fingerprint changed") for v in plan.values())
    assert snapshot(root) == before, "a dry run wrote into the root"
    # a real run then does exactly what the plan said
    run_out = cli(*toy(root, "--set", "objects.max_extent_m=0.31"))
    assert "toy.numbers" in run_out and "6 already done, 0 ran" in run_out
    assert "toy.sums                  6 units: 0 already done, 6 ran" in run_out


def test_dry_run_lists_failed_units_as_retry(cli, tmp_path, monkeypatch):
    root = tmp_path / "root"
    monkeypatch.setenv("HOMEGRASP_TOY_REJECT", "u002")
    cli(*toy(root), code=1)
    plan = plan_lines(cli(*toy(root, "--dry-run")))
    assert plan["toy.numbers/u002"].startswith("retry: failed before [rejected] UnitRejected: toy unit u002")
    assert plan["toy.sums/u002"].startswith("retry: failed before [error] KeyError")  # its input is missing
    assert "toy.numbers/u001" not in plan


def test_dry_run_reports_incomplete_inputs_and_unknown_stages(cli, tmp_path):
    root = tmp_path / "root"
    out = cli("run", "--preset", "tiny", "--out", str(root), "--stages", "toy.sums", "--stage-plugin", str(TOY_PLUGIN),
              "--dry-run", code=2)
    assert "needs toy.numbers" in out
    assert "unknown stage" in cli("run", "--preset", "tiny", "--out", str(root), "--stages", "no.such", "--dry-run",
                                  code=2)
    assert not root.exists()


def test_status_check_digest_on_a_toy_root(cli, tmp_path):
    root = tmp_path / "root"
    cli(*toy(root))
    status = cli("status", str(root), "--stage-plugin", str(TOY_PLUGIN))
    assert "toy.numbers          done     6   failed    0   pending     0" in status
    digest = cli("digest", str(root), "--stage-plugin", str(TOY_PLUGIN)).split()
    assert len(digest[0]) == 64 and digest[1:] == ["(13", "units)"]
    # the same digest as the subprocess CLI computes
    assert hg(tmp_path, "digest", str(root)).stdout.split()[0] == digest[0]
    # `check` knows the registry only: a unit of an unregistered stage is a violation, never skipped
    assert "unit of unknown stage 'toy.sums'" in cli("check", str(root), code=1)


def test_check_a_valid_root_and_a_damaged_one(cli, tmp_path):
    root = tmp_path / "root"
    shard = build_valid_root(root)
    out = cli("check", str(root), "--stats")
    assert "checked 4 units" in out and ": 0 violations" in out and "train:" in out
    assert shard.is_dir()
    (root / "objects.prepare" / "blocks--a" / "marker.txt").write_text("changed after the commit")
    assert "objects.prepare/blocks--a" in cli("check", str(root), code=1)


def test_status_and_digest_of_a_missing_root(cli, tmp_path):
    assert "not a homegrasp dataset root" in cli("status", str(tmp_path / "nowhere"), code=2)


def test_layout_and_config_show(cli):
    layout = cli("layout")
    assert layout.startswith("# homegrasp on-disk layout")
    assert "## Stage `objects.grasps`" in layout and "## Stage `scenes.simulate`" in layout
    shown = yaml.safe_load(cli("config", "show", "--preset", "tiny", "--set", "run.seed=11"))
    assert shown["run"]["seed"] == 11
    assert "tiny" in cli("config", "presets")
    assert "run.seedx" in cli("config", "show", "--preset", "tiny", "--set", "run.seedx=1", code=2)


def test_dry_run_end_to_end_on_the_real_stages(tmp_path):
    """`homegrasp run --dry-run` in a subprocess with the registry's stages: all five listed, nothing written."""
    root = tmp_path / "data" / "root"
    out = hg(tmp_path, "run", "--preset", "tiny", "--out", str(root), "--dry-run").stdout
    assert not (tmp_path / "data").exists() and not (tmp_path / "cache").exists()
    for stage in ("objects.prepare", "objects.grasps", "furniture.annotate", "scenes.simulate", "dataset.balance"):
        assert f"run   {stage}/" in out
    assert out.splitlines()[-1].startswith("plan: ") and "units to run" in out.splitlines()[-1]


def test_every_command_is_mounted_whatever_sys_argv_says(monkeypatch):
    # The app is built at import, the same for `homegrasp digest` as for `homegrasp objects ...`.
    monkeypatch.setattr("sys.argv", ["homegrasp", "digest", "x"])
    group = typer.main.get_command(app)
    assert set(group.commands) == {"run", "status", "check", "digest", "layout", "config", "inspect", "stats", "export",
                                   "evaluate", "evaluate-report", "train-gpnetplus", "objects", "furniture", "cache"}
    assert set(group.commands["objects"].commands) == {"report", "stats", "preview"}
    assert set(group.commands["furniture"].commands) == {"preview", "stats", "report"}
    assert set(group.commands["config"].commands) == {"show", "presets"}
    assert set(group.commands["cache"].commands) == {"info", "prune"}


def test_root_config_names_what_is_wrong(tmp_path, cli):
    out = cli("status", str(tmp_path / "nowhere"), code=2)
    assert "is not a homegrasp dataset root" in out
