"""The real pipeline (tiny preset, every stage) gives the same bytes with 1 and 2 workers."""

from __future__ import annotations

import pytest

from conftest import digest_of, hg


@pytest.mark.slow
def test_tiny_pipeline_same_digest_with_one_and_two_workers(tmp_path, tiny_dataset):
    root = tmp_path / "w1"
    out = hg(tmp_path, "run", "--preset", "tiny", "--out", str(root), "--workers", "1", timeout=900).stdout
    assert "0 failed" in out.splitlines()[-1], out
    d1, d2 = digest_of(tmp_path, root), digest_of(tmp_path, tiny_dataset)
    assert d1 == d2
    check = hg(tmp_path, "check", str(tiny_dataset), "--stats", timeout=600).stdout
    assert "0 violations" in check and "train:" in check
    # A no-op re-run changes nothing.
    again = hg(tmp_path, "run", "--preset", "tiny", "--out", str(root), "--workers", "1").stdout
    assert "nothing to do" in again
    assert digest_of(tmp_path, root) == d1
