"""The host's cache of local input-unit copies is bounded (issue 21, item 3).

- least recently used entries go first, down to the limit;
- an entry leased by another process (a worker inside a unit) is never evicted; once
  that process is gone (even killed: its flock goes with it) the entry can go;
- abandoned downloads of killed processes are removed, downloads in progress are not;
- ``homegrasp cache info|prune`` report and trim the unit copies and the CoACD cache;
- on a real S3-compatible server (moto): toy units whose inputs exceed
  ``engine.worker_cache_bytes`` still run, with the same digest as a local run, and the
  cache ends within the limit.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest
from typer.testing import CliRunner

from homegrasp.cli.app import app
from homegrasp.pipeline.input_cache import InputCache, tree_bytes
from homegrasp.pipeline.testing import LocalS3Server

from conftest import REPO, environ_set, invoke_cli, root_digest, s3_environ, toy_run_args


def _fetch_from(source: Path):
    def fetch(dest: Path) -> None:
        tmp = dest.with_name(f".{dest.name}.{uuid.uuid4().hex[:8]}")
        shutil.copytree(source, tmp)
        os.rename(tmp, dest)
    return fetch


def _unit(tmp_path: Path, name: str, nbytes: int) -> Path:
    src = tmp_path / "src" / name
    src.mkdir(parents=True)
    (src / "data.bin").write_bytes(os.urandom(nbytes))
    return src


def test_least_recently_used_entries_go_first_down_to_the_limit(tmp_path):
    cache = InputCache(tmp_path / "units", limit_bytes=10**9)
    for i, name in enumerate(("a", "b", "c")):
        cache.lease("s", name, f"{i:024d}", _fetch_from(_unit(tmp_path, name, 1000)))
        cache.release()
        time.sleep(0.02)
    cache.lease("s", "a", f"{0:024d}", _fetch_from(tmp_path / "src" / "a"))  # a used again: b is now the oldest
    cache.release()
    assert sorted(e.name.split(".")[0] for e in cache.entries()) == ["a", "b", "c"]
    assert cache.trim(2500) == (1, 1000)
    assert sorted(e.name.split(".")[0] for e in cache.entries()) == ["a", "c"]
    assert not (tmp_path / "units" / "s" / f"b.{1:024d}").exists()
    assert not (tmp_path / "units" / "s" / f".b.{1:024d}.lease").exists()
    # Leasing an entry beyond the limit keeps it (in use) and evicts the others.
    small = InputCache(tmp_path / "units", limit_bytes=1500)
    path = small.lease("s", "d", f"{3:024d}", _fetch_from(_unit(tmp_path, "d", 2000)))
    assert (path / "data.bin").stat().st_size == 2000
    assert [e.name.split(".")[0] for e in small.entries()] == ["d"]
    small.release()  # no longer in use and alone above the limit: gone
    assert small.entries() == [] and tree_bytes(tmp_path / "units") == 0


_HOLDER = """
import sys
from pathlib import Path
from homegrasp.pipeline.input_cache import InputCache
cache = InputCache(Path(sys.argv[1]), limit_bytes=0)
path = cache.lease("s", "held", "0" * 24, lambda dest: (_ for _ in ()).throw(AssertionError("must be cached")))
print(path, flush=True)
sys.stdin.readline()
"""


def test_an_entry_in_use_by_another_process_is_never_evicted(tmp_path):
    cache = InputCache(tmp_path / "units", limit_bytes=0)
    cache.lease("s", "held", "0" * 24, _fetch_from(_unit(tmp_path, "held", 500)))
    cache.release()
    assert cache.entries() == []  # limit 0: the released entry went at once
    cache.limit_bytes = 10**6
    cache.lease("s", "held", "0" * 24, _fetch_from(tmp_path / "src" / "held"))
    cache.release()
    holder = subprocess.Popen([sys.executable, "-c", _HOLDER, str(tmp_path / "units")], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True, env=dict(os.environ, PYTHONPATH=str(REPO)))
    try:
        assert holder.stdout is not None
        held = Path(holder.stdout.readline().strip())
        assert cache.trim(0) == (0, 0) and (held / "data.bin").is_file()
        assert [e.in_use for e in cache.entries()] == [True]
        holder.send_signal(signal.SIGKILL)  # dies inside its unit: the kernel drops its lock
        holder.wait()
        assert cache.trim(0) == (1, 500) and not held.exists()
    finally:
        if holder.poll() is None:
            holder.kill()
            holder.wait()


def test_abandoned_downloads_are_removed_and_downloads_in_progress_kept(tmp_path):
    cache = InputCache(tmp_path / "units", limit_bytes=10**6)
    stage = tmp_path / "units" / "s"
    stage.mkdir(parents=True)
    abandoned = stage / f".gone.{'1' * 24}.0123abcd"
    abandoned.mkdir()
    (abandoned / "part").write_bytes(b"x" * 100)
    in_progress: list[Path] = []

    def slow_fetch(dest: Path) -> None:
        tmp = dest.with_name(f".{dest.name}.feedbeef")
        tmp.mkdir()
        in_progress.append(tmp)
        InputCache(tmp_path / "units", limit_bytes=0).trim()  # another process trims meanwhile
        assert tmp.is_dir(), "a download in progress was deleted"
        (tmp / "data.bin").write_bytes(b"y" * 10)
        os.rename(tmp, dest)

    cache.lease("s", "new", "2" * 24, slow_fetch)
    assert in_progress and not abandoned.exists()
    cache.release()


def test_cache_info_and_prune_commands(tmp_path):
    cache = InputCache(tmp_path / "units", limit_bytes=10**6)
    for i, name in enumerate(("a", "b")):
        cache.lease("objects.prepare", name, f"{i:024d}", _fetch_from(_unit(tmp_path, name, 3000)))
        cache.release()
        time.sleep(0.02)
    coacd = tmp_path / "coacd"
    coacd.mkdir()
    for i in range(3):
        (coacd / f"{i:064x}.npz").write_bytes(b"h" * 1000)
        os.utime(coacd / f"{i:064x}.npz", (1000.0 + i, 1000.0 + i))
    runner = CliRunner()
    info = runner.invoke(app, ["cache", "info", "--cache", str(tmp_path)])
    assert info.exit_code == 0, info.output
    assert "unit copies: 2 entries, 6,000 bytes (0 in use)" in info.output, info.output
    assert "objects.prepare: 2 entries, 6,000 bytes" in info.output
    assert "coacd: 3 files, 3,000 bytes" in info.output
    pruned = runner.invoke(app, ["cache", "prune", "--cache", str(tmp_path), "--max-bytes", "4KB",
                                 "--coacd-max-bytes", "1500"])
    assert pruned.exit_code == 0, pruned.output
    assert "unit copies: evicted 1 entries (3,000 bytes); 3,000 bytes left" in pruned.output, pruned.output
    assert "coacd: deleted 2 files (2,000 bytes); 1,000 bytes left" in pruned.output, pruned.output
    assert [e.name for e in cache.entries()] == [f"b.{1:024d}"]  # a was the least recently used
    assert sorted(p.name for p in coacd.iterdir()) == [f"{2:064x}.npz"]  # the newest decomposition stays
    bad = runner.invoke(app, ["cache", "prune", "--cache", str(tmp_path), "--max-bytes", "lots"])
    assert bad.exit_code == 2 and "lots" in bad.output


@pytest.mark.slow
def test_units_with_inputs_above_the_limit_run_on_s3_and_the_cache_ends_under_it(tmp_path, toy_reference, toy_digest):
    units = "6"
    reference, expected = toy_reference(int(units)), toy_digest(int(units))  # a local run of the same units
    inputs_of_total = sum(tree_bytes(p) for p in (reference / "toy.sums").iterdir() if not p.name.startswith("."))
    one_numbers_unit = min(tree_bytes(p) for p in (reference / "toy.numbers").iterdir() if p.is_dir()
                           and not p.name.startswith("."))
    limit = inputs_of_total // 2
    assert limit < one_numbers_unit and limit < inputs_of_total  # every unit reading inputs exceeds the limit
    with LocalS3Server(log=tmp_path / "moto.log") as server:
        url = f"{server.make_bucket('homegrasp-cache')}/run"
        # in-process (nothing is killed); a cache of the test's own (not the test run's shared one): its
        # contents are what is checked
        with s3_environ(server), environ_set(HOMEGRASP_TOY_UNITS=units, HOMEGRASP_CACHE=str(tmp_path / "cache")):
            out = invoke_cli(*toy_run_args(url, "--workers", "2", "--set", f"engine.worker_cache_bytes={limit}")).stdout
            assert f"{2 * int(units) + 1} units ran, 0 failed" in out, out
            assert root_digest(url) == expected
    cache = InputCache(tmp_path / "cache" / "units", limit_bytes=limit)
    left = cache.entries()
    assert sum(e.bytes for e in left) <= limit, left
    assert not any(e.in_use for e in left)
    assert tree_bytes(tmp_path / "cache" / "units") <= limit + 64 * len(left)  # + the lease files' few bytes
    stage_dirs = [p for p in (tmp_path / "cache" / "units").iterdir()]
    assert {p.name for p in stage_dirs} >= {"toy.numbers", "toy.sums"}  # the inputs did go through the cache
    assert not [p for d in stage_dirs for p in d.iterdir() if p.is_dir() and p.name.startswith(".")]
