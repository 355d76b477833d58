"""Shared test helpers: run the real ``homegrasp`` CLI in a subprocess."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"
TOY_PLUGIN = REPO / "tests" / "engine_stages.py"
TOY_STAGES = "toy.numbers,toy.sums,toy.total"


def hg_command(*args: str) -> list[str]:
    return [sys.executable, "-m", "homegrasp.cli", *args]


def hg_env(tmp_path: Path, **extra: str) -> dict[str, str]:
    env = dict(os.environ)
    env["HOMEGRASP_CACHE"] = str(tmp_path / "cache")
    env["PYTHONPATH"] = str(REPO)
    env["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
    env.update(extra)
    return env


def hg(tmp_path: Path, *args: str, check: bool = True, timeout: float = 300, **extra: str) -> subprocess.CompletedProcess:
    proc = subprocess.run(hg_command(*args), cwd=REPO, env=hg_env(tmp_path, **extra), capture_output=True, text=True,
                          timeout=timeout)
    if check and proc.returncode != 0:
        raise AssertionError(f"homegrasp {' '.join(args)} exited {proc.returncode}\n{proc.stdout}\n{proc.stderr}")
    return proc


def toy_run_args(root: Path, *more: str) -> list[str]:
    return ["run", "--preset", "tiny", "--out", str(root), "--stages", TOY_STAGES, "--stage-plugin", str(TOY_PLUGIN),
            *more]


def digest_of(tmp_path: Path, root: Path) -> str:
    return hg(tmp_path, "digest", str(root)).stdout.split()[0]


@pytest.fixture
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip("../shared/data is not present")
    return SHARED_DATA


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory) -> Path:
    """A real dataset of the tiny preset (every stage, train split), built once per session
    with 2 workers through the CLI. Tests must only read it."""
    base = tmp_path_factory.mktemp("tiny_dataset")
    root = base / "root"
    out = hg(base, "run", "--preset", "tiny", "--out", str(root), "--workers", "2", timeout=900).stdout
    assert "0 failed" in out.splitlines()[-1], out
    return root


def package_modules() -> list[str]:
    """Every module of the installed package (``homegrasp.*``): the package tree ``homegrasp/``,
    its links ``homegrasp/<folder> -> ../<folder>`` followed. ``__main__`` modules run only as
    ``python -m`` (a subprocess: the end-to-end tests), so they are not counted."""
    out = []
    for dirpath, dirnames, filenames in os.walk(REPO / "homegrasp", followlinks=True):
        dirnames[:] = [d for d in dirnames if d != "__pycache__"]
        rel = Path(dirpath).relative_to(REPO / "homegrasp").parts
        out += [".".join(["homegrasp", *rel, *([] if f == "__init__.py" else [f[:-3]])])
                for f in filenames if f.endswith(".py") and f != "__main__.py"]
    return sorted(out)


def pytest_sessionfinish(session, exitstatus):
    """``make test-fast`` (HOMEGRASP_FAST_TIER=1): fail unless the tests it ran imported every module of
    the package in this process, so the fast tier never silently stops covering one."""
    if os.environ.get("HOMEGRASP_FAST_TIER") != "1" or exitstatus != 0:
        return
    missing = [m for m in package_modules() if m not in sys.modules]
    if missing:
        sys.stderr.write("\nthe fast tier imported none of these modules (add a non-slow test):\n  "
                         + "\n  ".join(missing) + "\n")
        session.exitstatus = 1
    else:
        sys.stdout.write(f"\nfast tier: all {len(package_modules())} modules of the package imported\n")
