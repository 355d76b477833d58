"""The real pipeline (tiny preset, every stage) gives the same bytes with 1 and 2 workers."""

from __future__ import annotations

import pytest

from conftest import invoke_cli, root_digest


@pytest.mark.slow
def test_tiny_pipeline_same_digest_with_one_and_two_workers(tmp_path, tiny_dataset):
    """``tiny_dataset`` ran on 2 pool workers (its upstream in-process, the rest through the CLI);
    here every stage runs from scratch in one process (in-process CLI, ``--workers 1``)."""
    root = tmp_path / "w1"
    out = invoke_cli("run", "--preset", "tiny", "--out", str(root), "--workers", "1").stdout
    assert "0 failed" in out.splitlines()[-1], out
    d1, d2 = root_digest(root), root_digest(tiny_dataset)
    assert d1 == d2
    assert invoke_cli("digest", str(root)).stdout.split()[0] == d1
    check = invoke_cli("check", str(tiny_dataset), "--stats").stdout
    assert "0 violations" in check and "train:" in check
    # A no-op re-run changes nothing.
    again = invoke_cli("run", "--preset", "tiny", "--out", str(root), "--workers", "1").stdout
    assert "nothing to do" in again
    assert root_digest(root) == d1
