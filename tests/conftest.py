"""Shared test helpers and the fixtures built once per test run.

- ``hg``: the real ``homegrasp`` CLI in a subprocess (for tests that kill a run, or need a fresh
  process); ``invoke_cli``: the same commands in-process through typer's ``CliRunner`` (no import
  cost). ``CLI_MODULE`` is the one place that names the CLI's module.
- One content-addressed cache per test run (``HOMEGRASP_CACHE``, CoACD decompositions and local
  copies of object-store units), shared by every test, subprocess and xdist worker; tests of the
  cache itself pass their own.
- Session fixtures built once per test run, across xdist workers (``build_once``): the tiny
  upstream root (objects, grasps, furniture of the tiny preset), the tiny dataset built on it, and
  the digests of the toy stages. Tests only read them; a test that writes copies the root first
  (``copy_root``).
- Scheduling on xdist workers (``pytest_collection_modifyitems``): the tests of a module that share
  a module-scoped fixture run on one worker (the fixture is built once, not once per worker), and
  the costliest work goes out first (slow tests, and groups by their size in slow tests), so no
  long test starts last and leaves one core idle at the end.
"""

from __future__ import annotations

import fcntl
import importlib
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"
TOY_PLUGIN = REPO / "tests" / "engine_stages.py"
TOY_STAGES = "toy.numbers,toy.sums,toy.total"
CLI_MODULE = "homegrasp.cli"  # `python -m CLI_MODULE` is `homegrasp`; CLI_MODULE.app.app its typer app
UPSTREAM = ("objects.prepare", "objects.grasps", "furniture.annotate")


def hg_command(*args: str) -> list[str]:
    return [sys.executable, "-m", CLI_MODULE, *args]


def hg_env(tmp_path: Path, **extra: str) -> dict[str, str]:
    """The environment of a CLI subprocess: this process's (with the run's shared ``HOMEGRASP_CACHE``;
    pass ``HOMEGRASP_CACHE=...`` for a cache of the test's own), loopback-only Ray, ``extra``."""
    env = dict(os.environ)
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


def cli_app():
    """The ``homegrasp`` typer app (imported on first use: it pulls in every stage)."""
    return importlib.import_module(CLI_MODULE + ".app").app


def invoke_cli(*args: str, code: int = 0):
    """``homegrasp ARGS`` in-process (typer's ``CliRunner``, this process's environment): asserts the exit
    code; the result has ``stdout``, ``stderr`` and ``output`` (both, interleaved), like ``hg``'s."""
    from typer.testing import CliRunner

    res = CliRunner().invoke(cli_app(), [str(a) for a in args])
    assert res.exit_code == code, f"homegrasp {' '.join(map(str, args))} -> {res.exit_code}\n{res.output}\n{res.exception!r}"
    return res


def toy_run_args(root: Path | str, *more: str) -> list[str]:
    return ["run", "--preset", "tiny", "--out", str(root), "--stages", TOY_STAGES, "--stage-plugin", str(TOY_PLUGIN),
            *more]


def root_digest(root: Path | str) -> str:
    """What ``homegrasp digest ROOT`` prints first, computed in this process."""
    from homegrasp.pipeline.store import open_store

    return open_store(root).dataset_digest()[0]


def copy_root(src: Path, dst: Path) -> Path:
    """A private, writable copy of the (local) dataset root ``src`` at ``dst``."""
    shutil.copytree(src, dst, symlinks=True)
    return dst


# -- built once per test run, across xdist workers ---------------------------------------------------------------


def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A directory of this test run that every xdist worker sees: the base temp directory, or under
    xdist its parent (each worker's base temp directory is a child of it)."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


@contextmanager
def _file_lock(path: Path) -> Iterator[None]:
    with open(path, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def build_once(tmp_path_factory: pytest.TempPathFactory, name: str, build: Callable[[Path], None]) -> Path:
    """``<run dir>/name``, filled by ``build(directory)`` once per test run: the first worker to get
    here builds it under a file lock, the others wait for it and reuse it. A failed build leaves
    nothing marked done (the next caller tries again and fails the same way)."""
    top = run_dir(tmp_path_factory)
    folder, done = top / name, top / f"{name}.done"
    with _file_lock(top / f"{name}.lock"):
        if not done.exists():
            shutil.rmtree(folder, ignore_errors=True)
            folder.mkdir(parents=True)
            build(folder)
            done.touch()
    return folder


@pytest.fixture(scope="session", autouse=True)
def shared_cache(tmp_path_factory) -> Path:
    """The run's one content-addressed cache (CoACD decompositions, object-store unit copies): set as
    ``HOMEGRASP_CACHE`` for this process, the CLI subprocesses and in-process engine runs."""
    path = run_dir(tmp_path_factory) / "homegrasp-cache"
    path.mkdir(parents=True, exist_ok=True)
    saved = os.environ.get("HOMEGRASP_CACHE")
    os.environ["HOMEGRASP_CACHE"] = str(path)
    yield path
    if saved is None:
        os.environ.pop("HOMEGRASP_CACHE", None)
    else:
        os.environ["HOMEGRASP_CACHE"] = saved


@pytest.fixture
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip("../shared/data is not present")
    return SHARED_DATA


@pytest.fixture(scope="session")
def tiny_upstream(tmp_path_factory) -> Path:
    """A root with the tiny preset's upstream stages committed (objects.prepare, objects.grasps,
    furniture.annotate), built once per run in-process on 2 pool workers. Tests must only read
    it: ``copy_root`` it (or use ``tiny_upstream_copy``) to run more stages on it."""
    from homegrasp.schemas.config import load_config

    from stage_runs import run_stages_for_test

    def build(folder: Path) -> None:
        report = run_stages_for_test(folder / "root", load_config("tiny"), stages=list(UPSTREAM), workers=2)
        assert report.failed == 0 and report.ran > 0, report

    return build_once(tmp_path_factory, "tiny_upstream", build) / "root"


@pytest.fixture
def tiny_upstream_copy(tiny_upstream, tmp_path) -> Path:
    """A private copy of ``tiny_upstream`` (``tmp_path/upstream``) to run downstream stages on."""
    return copy_root(tiny_upstream, tmp_path / "upstream")


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory, tiny_upstream) -> Path:
    """A real dataset of the tiny preset (every stage, train split): the stages after the upstream
    run with 2 workers through the CLI on a copy of ``tiny_upstream``, once per run. Tests must only
    read it."""

    def build(folder: Path) -> None:
        root = copy_root(tiny_upstream, folder / "root")
        out = hg(folder, "run", "--preset", "tiny", "--out", str(root), "--workers", "2", timeout=900).stdout
        assert "0 failed" in out.splitlines()[-1], out

    return build_once(tmp_path_factory, "tiny_dataset", build) / "root"


@contextmanager
def environ_set(**values: str) -> Iterator[None]:
    """Set environment variables of this process for the ``with`` block, then restore them."""
    saved = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@contextmanager
def s3_environ(server) -> Iterator[None]:
    """This process's environment pointed at ``server`` (``LocalS3Server``) for the ``with`` block:
    in-process readers (zarr, s3fs) find it like the CLI does. fsspec reuses an S3FileSystem made
    for an earlier server (it caches instances by their arguments, not the environment): the block
    starts and ends without one."""
    import s3fs

    with environ_set(**server.env()):
        s3fs.S3FileSystem.clear_instance_cache()
        try:
            yield
        finally:
            s3fs.S3FileSystem.clear_instance_cache()


@pytest.fixture(scope="session")
def toy_reference(tmp_path_factory) -> Callable[[int], Path]:
    """``toy_reference(n)``: a root of the toy stages (tests/engine_stages.py) with ``n`` units
    (``HOMEGRASP_TOY_UNITS``) run from scratch into a local directory, in-process on one worker;
    each ``n`` once per test run. Tests must only read it."""
    from homegrasp.schemas.config import load_config

    from stage_runs import run_stages_for_test

    def root(units: int) -> Path:
        def build(folder: Path) -> None:
            with environ_set(HOMEGRASP_TOY_UNITS=str(units)):
                report = run_stages_for_test(folder / "root", load_config("tiny"), stages=TOY_STAGES.split(","),
                                             plugins=(str(TOY_PLUGIN),))
            assert report.failed == 0 and report.ran == 2 * units + 1, report
            (folder / "digest.json").write_text(json.dumps({"digest": root_digest(folder / "root")}))

        return build_once(tmp_path_factory, f"toy_reference_{units}", build) / "root"

    return root


@pytest.fixture(scope="session")
def toy_digest(toy_reference) -> Callable[[int], str]:
    """``toy_digest(n)``: the digest of ``toy_reference(n)`` (the reference the Ray, kill and
    object-store runs must equal)."""

    def digest(units: int) -> str:
        return json.loads((toy_reference(units).parent / "digest.json").read_text())["digest"]

    return digest


# -- the fast tier -------------------------------------------------------------------------------------------------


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


DURATIONS = REPO / "tests" / "durations.json"  # nodeid -> seconds (setup + call + teardown), `make test-durations`
UNTIMED_S = {"slow": 10.0, "fast": 0.5}           # the weight of a test durations.json does not know yet


def _xdist_group(item: pytest.Item) -> str | None:
    mark = item.get_closest_marker("xdist_group")
    return None if mark is None else str(mark.args[0] if mark.args else mark.kwargs.get("name", "default"))


def pytest_collection_modifyitems(config, items):
    """Group the tests of a module that use one of its module-scoped fixtures (``xdist_group`` =
    the module's path) unless they have a group already; then order the work longest first
    (the LPT rule): a group or a lone test weighs the seconds ``durations.json`` recorded for its
    tests (``UNTIMED_S`` for a test it does not know), ties keep the collection order.
    ``make test`` passes ``--no-loadscope-reorder`` so that xdist keeps this order."""
    for item in items:
        if _xdist_group(item) is not None:
            continue
        # pytest's per-item fixture closure (``_fixtureinfo``) is the one place that knows each
        # fixture's scope and where it is defined.
        info = getattr(item, "_fixtureinfo", None)
        module = item.nodeid.split("::")[0]
        scopes = {d.scope for fds in (info.name2fixturedefs.values() if info else ()) for d in fds if d.baseid == module}
        if "module" in scopes:
            item.add_marker(pytest.mark.xdist_group(module))
    known = json.loads(DURATIONS.read_text()) if DURATIONS.is_file() else {}
    weight: dict[str, float] = {}
    scope = [_xdist_group(item) or item.nodeid for item in items]
    for item, key in zip(items, scope):
        untimed = UNTIMED_S["slow" if item.get_closest_marker("slow") else "fast"]
        weight[key] = weight.get(key, 0.0) + float(known.get(item.nodeid, untimed))
    order = sorted(range(len(items)), key=lambda i: -weight[scope[i]])
    items[:] = [items[i] for i in order]


_measured: dict[str, float] = {}


def pytest_runtest_logreport(report):
    """Sum each test's phases (on the xdist controller too) for ``make test-durations``."""
    if os.environ.get("HOMEGRASP_RECORD_DURATIONS") == "1":
        _measured[report.nodeid] = _measured.get(report.nodeid, 0.0) + report.duration


def _imported_package_modules() -> set[str]:
    return {m for m in sys.modules if m == "homegrasp" or m.startswith("homegrasp.")}


def pytest_sessionfinish(session, exitstatus):
    if _measured and not os.environ.get("PYTEST_XDIST_WORKER"):
        known = json.loads(DURATIONS.read_text()) if DURATIONS.is_file() else {}
        known.update({k: round(v, 1) for k, v in _measured.items()})
        DURATIONS.write_text(json.dumps(dict(sorted(known.items())), indent=0) + "\n")
    _check_fast_tier(session, exitstatus)


def _check_fast_tier(session, exitstatus):
    """``make test-fast`` (HOMEGRASP_FAST_TIER=1): fail unless the tests it ran imported every module of
    the package, so the fast tier never silently stops covering one. Under xdist each worker writes
    what it imported into the run directory and the controller checks the union."""
    if os.environ.get("HOMEGRASP_FAST_TIER") != "1":
        return
    factory = session.config._tmp_path_factory
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    if worker:
        (run_dir(factory) / f"imported-{worker}.json").write_text(json.dumps(sorted(_imported_package_modules())))
        return
    if exitstatus != 0:
        return
    imported = _imported_package_modules()
    for path in factory.getbasetemp().glob("imported-*.json"):
        imported |= set(json.loads(path.read_text()))
    missing = [m for m in package_modules() if m not in imported]
    if missing:
        sys.stderr.write("\nthe fast tier imported none of these modules (add a non-slow test):\n  "
                         + "\n  ".join(missing) + "\n")
        session.exitstatus = 1
    else:
        sys.stdout.write(f"\nfast tier: all {len(package_modules())} modules of the package imported\n")
