"""A killed driver leaves nothing behind (issue 21, item 8).

- The real CLI driver with ``--workers 2``, ``kill -9`` of the driver alone (not its
  process group) while both pool workers run a unit: the workers are gone within a
  few seconds (the kernel's parent-death signal).
- The fallback where that signal is unavailable: the parent-pid watchdog thread alone
  ends an orphaned child.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import REPO, hg_command, hg_env, toy_run_args


def _alive(pid: int) -> bool:
    """The process exists and is not a zombie (a dead child nobody reaped holds no memory)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return False
    return stat.rsplit(")", 1)[1].split()[0] not in ("Z", "X")


def _children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out += [int(c) for c in (task / "children").read_text().split()]
        except OSError:
            continue
    return sorted(set(out))


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def _wait_gone(pids: list[int], seconds: float) -> list[int]:
    deadline = time.time() + seconds
    while time.time() < deadline:
        alive = [p for p in pids if _alive(p)]
        if not alive:
            return []
        time.sleep(0.1)
    return [p for p in pids if _alive(p)]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.slow
def test_kill_9_of_the_driver_ends_its_pool_workers(tmp_path):
    root = tmp_path / "root"
    # Units that sleep long enough that both workers are inside a unit when the driver dies.
    proc = subprocess.Popen(hg_command(*toy_run_args(root, "--workers", "2")), cwd=REPO,
                            env=hg_env(tmp_path, HOMEGRASP_TOY_DELAY_S="60", HOMEGRASP_TOY_UNITS="4"),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    workers: list[int] = []
    try:
        deadline = time.time() + 120
        while time.time() < deadline:
            workers = [c for c in _children(proc.pid) if "multiprocessing" in _cmdline(c)
                       and "resource_tracker" not in _cmdline(c)]
            tmp_dirs = list((root / "toy.numbers" / ".tmp").glob("*")) if (root / "toy.numbers").is_dir() else []
            if len(workers) == 2 and len(tmp_dirs) == 2:
                break
            assert proc.poll() is None, "the driver exited before its workers started a unit"
            time.sleep(0.2)
        assert len(workers) == 2 and len(tmp_dirs) == 2, f"workers {workers}, attempts {tmp_dirs}"
        descendants = [c for w in [proc.pid] for c in _children(w)]
        os.kill(proc.pid, signal.SIGKILL)  # the driver only: its workers are not signalled by anyone
        proc.wait()
        left = _wait_gone(descendants, 5.0)
        assert not left, f"orphans of the killed driver still alive: {[(p, _cmdline(p)) for p in left]}"
    finally:
        for pid in [proc.pid, *workers]:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
        proc.wait()


_ORPHAN = """
import os, sys, time
from homegrasp.pipeline import worker_lifetime
worker_lifetime.set_parent_death_signal = lambda *a: False   # the fallback alone
worker_lifetime.exit_with_parent(os.getppid(), poll_s=0.1)
print(os.getpid(), flush=True)
time.sleep(120)
"""

_PARENT = """
import subprocess, sys, time
child = subprocess.Popen([sys.executable, "-c", sys.argv[1]], stdout=sys.stdout)
time.sleep(120)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_the_parent_watchdog_ends_an_orphan_without_the_death_signal():
    env = dict(os.environ, PYTHONPATH=str(REPO))
    parent = subprocess.Popen([sys.executable, "-c", _PARENT, _ORPHAN], stdout=subprocess.PIPE, text=True, env=env,
                              start_new_session=True)
    child = 0
    try:
        assert parent.stdout is not None
        child = int(parent.stdout.readline())
        time.sleep(0.3)
        assert _alive(child), "the child must live while its parent does"
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait()
        assert not _wait_gone([child], 3.0), "the orphan outlived its parent"
    finally:
        for pid in (parent.pid, child):
            if pid and _alive(pid):
                os.kill(pid, signal.SIGKILL)
        parent.wait()
