"""A regular (non-editable) install: one import package ``homegrasp``, nothing else on
sys.path, package data included, and the training package importable in an environment
with only numpy + scipy + zarr (no Ray, pybullet or matplotlib) — README "Layout"."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from importlib import metadata
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
LINKED = ("pipeline", "stages", "schemas", "training", "object_sets", "furniture_annotations")
pytestmark = pytest.mark.slow


def _run(*args: str, cwd: Path, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(list(args), cwd=cwd, env=env, capture_output=True, text=True, timeout=900)


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    # Built from a copy: setuptools writes build/ and *.egg-info next to the sources.
    src = out / "src"
    # symlinks=True: the copy keeps the committed links homegrasp/<folder> -> ../<folder> as links, as a checkout does
    shutil.copytree(REPO, src, symlinks=True, ignore=shutil.ignore_patterns(".git", ".venv", "build", "*.egg-info", "data",
                                                             "__pycache__", "results", ".pytest_cache"))
    res = _run(sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "-w", str(out), str(src), cwd=out)
    assert res.returncode == 0, res.stderr
    return next(out.glob("homegrasp-*.whl"))


@pytest.fixture(scope="module")
def light_venv(tmp_path_factory, wheel) -> Path:
    """A clean venv with numpy + scipy + zarr (the versions of this environment) and homegrasp --no-deps."""
    venv = tmp_path_factory.mktemp("venv") / "v"
    assert _run(sys.executable, "-m", "venv", "--without-pip", str(venv), cwd=venv.parent).returncode == 0
    py = str(venv / "bin" / "python")
    pins = [f"{d}=={metadata.version(d)}" for d in ("numpy", "scipy", "zarr", "numcodecs")]
    # --no-compile: the test imports a few modules of these; byte-compiling all of scipy costs ~6 CPU-s
    res = _run(sys.executable, "-m", "pip", "--python", py, "install", "--quiet", "--no-compile", *pins, cwd=venv.parent)
    assert res.returncode == 0, res.stderr
    res = _run(sys.executable, "-m", "pip", "--python", py, "install", "--quiet", "--no-deps", str(wheel),
               cwd=venv.parent)
    assert res.returncode == 0, res.stderr
    return venv


def test_wheel_holds_one_package_with_its_data(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names if not n.startswith("homegrasp-")}
    assert tops == {"homegrasp"}, tops
    # every module of the package folders, once, as a regular file under its homegrasp.* path
    modules = {f"homegrasp/{p.relative_to(REPO).as_posix()}" for folder in LINKED for p in (REPO / folder).rglob("*.py")
               if "__pycache__" not in p.parts}
    modules |= {p.relative_to(REPO).as_posix() for p in [*(REPO / "homegrasp").glob("*.py"),
                                                         *(REPO / "homegrasp" / "cli").glob("*.py")]}
    assert modules <= set(names), sorted(modules - set(names))[:5]
    assert len(names) == len(set(names))
    info = {i.filename: i for i in zipfile.ZipFile(wheel).infolist()}
    assert not any((i.external_attr >> 16) & 0o170000 == 0o120000 for i in info.values()), "a link in the wheel"
    for f in ("homegrasp/registry.py", "homegrasp/cli/app.py", "homegrasp/stages/scenes/scene_simulation.py",
              "homegrasp/schemas/presets/tiny.yaml", "homegrasp/schemas/LAYOUT.md", "homegrasp/object_sets/blocks.yaml",
              "homegrasp/furniture_annotations/table-000.json", "homegrasp/training/loader.py",
              "homegrasp/pipeline/io/ros_stand_ins/pal_urdf_utils/urdf/deg_to_rad.urdf.xacro"):
        assert f in names, f


def test_training_imports_without_ray_pybullet_matplotlib(light_venv, tmp_path):
    code = """
import importlib.util, sys
for name in ("pipeline", "stages", "schemas", "training", "object_sets"):
    try:
        __import__(name)
    except ImportError:
        pass
    else:
        raise SystemExit(f"{name} is importable: a generic top-level package leaked")
for heavy in ("ray", "pybullet", "matplotlib", "trimesh", "torch"):
    assert importlib.util.find_spec(heavy) is None, heavy + " is installed in the light venv"
import homegrasp.training
from homegrasp.training import GraspDataset
assert not {"ray", "pybullet", "matplotlib"} & set(sys.modules)
print("ok", homegrasp.training.__file__)
"""
    res = _run(str(light_venv / "bin" / "python"), "-c", code, cwd=tmp_path)
    assert res.returncode == 0 and res.stdout.startswith("ok"), res.stdout + res.stderr
    assert "site-packages" in res.stdout


def test_regular_install_runs_the_cli(light_venv, tmp_path):
    # The installed wheel with this environment's dependencies on PYTHONPATH (their
    # directory has no homegrasp package: the editable install here is only a path hook).
    env = {**os.environ, "PYTHONPATH": sysconfig.get_paths()["purelib"]}
    py = str(light_venv / "bin" / "python")
    res = _run(py, "-c", "import homegrasp.registry, homegrasp.cli.app as c; print(c.__file__)", cwd=tmp_path,
               env=env)
    assert res.returncode == 0 and str(light_venv) in res.stdout, res.stdout + res.stderr
    res = _run(py, "-m", "homegrasp.cli", "layout", cwd=tmp_path, env=env)
    assert res.returncode == 0, res.stderr
    assert res.stdout == (REPO / "schemas" / "LAYOUT.md").read_text()
