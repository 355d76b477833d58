"""A pool worker process lives no longer than the driver that started it.

A ``kill -9`` of the driver (or an OOM kill, or a crash) runs no clean-up code, so the
pool's own shutdown never reaches the workers: they would live on as orphans (parent
pid 1), each holding its memory. Two mechanisms, set up by the pool's initializer in
every worker process:

- Linux: ``prctl(PR_SET_PDEATHSIG, SIGKILL)``: the kernel kills the worker the moment
  its parent dies, whatever kills the parent, even while the worker is inside a long
  C call (pybullet, CoACD). The signal fires when the *thread* that created the
  worker exits, so the pool must be created by a thread that lives as long as the
  pool (the engine creates it in the driver's main thread).
- Everywhere (and as the fallback where ``prctl`` is missing or fails): a daemon
  thread that polls the parent pid every ``poll_s`` seconds and kills its own process
  once the parent is gone (the worker was re-parented).

A worker killed this way leaves at most a private temporary attempt directory, which
the next run's clean-up removes; a unit is committed atomically or not at all.
Ray workers are not affected: Ray manages the lifetime of its own worker processes.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
import threading
import time

PR_SET_PDEATHSIG = 1  # linux/prctl.h


def set_parent_death_signal(sig: int = signal.SIGKILL) -> bool:
    """Ask the Linux kernel to send ``sig`` to this process when its parent dies.

    Returns False where that is not available (not Linux, no libc, prctl refused)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _die_when_orphaned(parent_pid: int, poll_s: float) -> None:
    while True:
        if os.getppid() != parent_pid:
            os.kill(os.getpid(), signal.SIGKILL)
        time.sleep(poll_s)


def exit_with_parent(parent_pid: int, poll_s: float = 1.0) -> None:
    """Make this process end when process ``parent_pid`` (its parent) ends.

    Call it first thing in a child process (a pool initializer). If the parent died
    already (before the death signal was armed), the process kills itself at once."""
    set_parent_death_signal()
    if os.getppid() != parent_pid:
        os.kill(os.getpid(), signal.SIGKILL)
    threading.Thread(target=_die_when_orphaned, args=(parent_pid, poll_s), daemon=True,
                     name="homegrasp-parent-watch").start()
