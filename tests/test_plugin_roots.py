"""Commands on a root with plugin stages (issue 21, item 5): ``check --stage-plugin`` checks the
units of the synthetic ``scale.trivial`` stage (tests/scale_stages.py, the stage of
``bench/engine_scale.py``) instead of reporting each as a unit of an unknown stage, and
still finds a damaged one; ``status`` and ``digest`` take ``--stage-plugin`` too."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from homegrasp.cli.app import app

SCALE_PLUGIN = Path(__file__).resolve().parent / "scale_stages.py"


def _cli(*args: str) -> tuple[int, str]:
    res = CliRunner().invoke(app, list(args))
    return res.exit_code, res.output


def test_check_with_the_stage_plugin_checks_plugin_units(tmp_path, monkeypatch):
    monkeypatch.setenv("HOMEGRASP_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("HOMEGRASP_SCALE_UNITS", "25")
    root = tmp_path / "root"
    code, out = _cli("run", "--preset", "tiny", "--out", str(root), "--stages", "scale.trivial",
                     "--stage-plugin", str(SCALE_PLUGIN), "--workers", "1")
    assert code == 0 and "25 units ran, 0 failed" in out, out
    code, out = _cli("check", str(root))
    assert code == 1 and out.count("unit of unknown stage 'scale.trivial'") == 25, out
    code, out = _cli("check", str(root), "--stage-plugin", str(SCALE_PLUGIN))
    assert code == 0 and "checked 25 units" in out and ": 0 violations" in out, out
    (root / "scale.trivial" / "t0000007" / "value.json").write_text('{"key": "t0000007", "value": 0.5}')
    code, out = _cli("check", str(root), "--stage-plugin", str(SCALE_PLUGIN))
    assert code == 1 and "scale.trivial/t0000007" in out and "digest" in out, out


def test_status_and_digest_take_the_stage_plugin(tmp_path, monkeypatch):
    """``status --stage-plugin`` counts the plugin stage's units (without it the stage is not
    known, so it is not listed); ``digest --stage-plugin`` gives the same digest without the
    note that names units of unknown stages."""
    from homegrasp.pipeline.store import open_store

    monkeypatch.setenv("HOMEGRASP_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("HOMEGRASP_SCALE_UNITS", "12")
    root = tmp_path / "root"
    code, out = _cli("run", "--preset", "tiny", "--out", str(root), "--stages", "scale.trivial",
                     "--stage-plugin", str(SCALE_PLUGIN), "--workers", "1")
    assert code == 0, out
    code, out = _cli("status", str(root), "--stage-plugin", str(SCALE_PLUGIN))
    assert code == 0 and "scale.trivial" in out and "done    12   failed    0   pending     0" in out, out
    code, out = _cli("status", str(root))
    assert "scale.trivial" not in out, out
    digest, n = open_store(root).dataset_digest()
    res = CliRunner().invoke(app, ["digest", str(root)])
    assert res.exit_code == 0 and res.stdout.strip() == f"{digest}  ({n} units)" and n == 12
    assert "note: units of unknown stages counted: scale.trivial" in res.stderr
    res = CliRunner().invoke(app, ["digest", str(root), "--stage-plugin", str(SCALE_PLUGIN)])
    assert res.exit_code == 0 and res.stdout.strip() == f"{digest}  ({n} units)" and res.stderr == ""
