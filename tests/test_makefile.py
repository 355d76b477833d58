"""`make dataset` forwards its variables to `homegrasp run` (dry run: nothing is executed)."""

import shutil
import subprocess

import pytest

from conftest import REPO


@pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed")
def test_make_dataset_forwards_its_variables():
    out = subprocess.run(["make", "-n", "-W", "pyproject.toml", "dataset", "SPLIT=val", "PRESET=tiny", "OUT=somewhere",
                          "WORKERS=3", "EXECUTOR=ray", "RAY_ADDRESS=127.0.0.1:6379", "SEED=7"],
                         cwd=REPO, capture_output=True, text=True, check=True).stdout
    run_line = [line for line in out.splitlines() if "homegrasp run" in line]
    assert run_line, out
    assert run_line[0].split("homegrasp run", 1)[1].split() == [
        "--preset", "tiny", "--split", "val", "--out", "somewhere", "--executor", "ray", "--workers", "3",
        "--ray-address", "127.0.0.1:6379", "--seed", "7"]
    default = subprocess.run(["make", "-n", "-W", "pyproject.toml", "dataset"], cwd=REPO, capture_output=True,
                             text=True, check=True).stdout
    assert "--preset default --split train --out data --executor local" in default
