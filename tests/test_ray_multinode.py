"""Losing a whole Ray node mid-run: two "machines" in network namespaces this test creates.

Host A (10.231.<n>.1) runs the Ray head and the driver; host B (10.231.<n>.2) joins as a
worker node. Both live in namespaces made here and joined by one veth pair, so no
traffic leaves them. When B is running a unit, every process in B is SIGKILLed (the
machine dies); the run must finish with nothing missing or duplicated and the digest
of a local run. Skipped where network namespaces cannot be created (not root, no iproute2).
"""

from __future__ import annotations

import os
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from homegrasp.pipeline.store import open_store

from conftest import REPO, hg_command, hg_env, root_digest, toy_run_args

pytestmark = [pytest.mark.ray, pytest.mark.slow, pytest.mark.xdist_group("cluster")]


def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True)


def _pids(ns: str) -> list[int]:
    out = _ip("netns", "pids", ns).stdout.split()
    return [int(p) for p in out if p.isdigit()]


def _comm(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/comm").read_text().strip()
    except OSError:
        return ""


@pytest.fixture
def two_hosts():
    if shutil.which("ip") is None or os.geteuid() != 0:
        pytest.skip("network namespaces need root and iproute2")
    tag = f"hg{os.getpid() % 100000}"
    a, b, subnet = f"{tag}a", f"{tag}b", 200 + os.getpid() % 50
    if _ip("netns", "add", a).returncode != 0:
        pytest.skip("cannot create network namespaces here")
    _ip("netns", "add", b)
    steps = [("link", "add", f"{tag}va", "type", "veth", "peer", "name", f"{tag}vb"),
             ("link", "set", f"{tag}va", "netns", a), ("link", "set", f"{tag}vb", "netns", b),
             ("-n", a, "addr", "add", f"10.231.{subnet}.1/24", "dev", f"{tag}va"),
             ("-n", b, "addr", "add", f"10.231.{subnet}.2/24", "dev", f"{tag}vb"),
             ("-n", a, "link", "set", f"{tag}va", "up"), ("-n", b, "link", "set", f"{tag}vb", "up"),
             ("-n", a, "link", "set", "lo", "up"), ("-n", b, "link", "set", "lo", "up")]
    base = Path(tempfile.mkdtemp(prefix="hgns"))
    try:
        for step in steps:
            res = _ip(*step)
            if res.returncode != 0:
                pytest.skip(f"cannot wire the test hosts: ip {' '.join(step)}: {res.stderr.strip()}")
        yield {"a": a, "b": b, "ip_a": f"10.231.{subnet}.1", "ip_b": f"10.231.{subnet}.2", "base": base}
    finally:
        for ns in (a, b):
            for pid in _pids(ns):
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
        time.sleep(0.5)
        _ip("netns", "del", a)
        _ip("netns", "del", b)  # deleting a namespace removes its end of the veth pair
        shutil.rmtree(base, ignore_errors=True)


def test_losing_a_ray_node_mid_run_loses_nothing(tmp_path, two_hosts, toy_digest):
    h = two_hosts
    expected = toy_digest(8)

    token = h["base"] / "auth_token"
    token.write_text(secrets.token_hex(32))
    # Multi-node needs this set to 1; inside the namespaces the only interfaces are lo and the veth.
    env = dict(os.environ, RAY_AUTH_TOKEN_PATH=str(token), RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER="1",
               RAY_USAGE_STATS_ENABLED="0")
    ray_bin = str(Path(sys.executable).with_name("ray"))
    port = 26400
    for ns, args in ((h["a"], ["--head", f"--node-ip-address={h['ip_a']}", f"--port={port}",
                               f"--temp-dir={h['base'] / 'a'}", "--include-dashboard=false"]),
                     (h["b"], [f"--address={h['ip_a']}:{port}", f"--node-ip-address={h['ip_b']}"])):
        node_env = dict(env, TMPDIR=str(h["base"] / ns))
        (h["base"] / ns).mkdir()
        subprocess.run(["ip", "netns", "exec", ns, ray_bin, "start", *args, "--num-cpus=1", "--disable-usage-stats", "--include-log-monitor=false"],
                       env=node_env, check=True, capture_output=True, timeout=180)

    root = tmp_path / "ray"
    run_env = hg_env(tmp_path, HOMEGRASP_TOY_UNITS="8", HOMEGRASP_TOY_DELAY_S="1.0")
    run_env.update(env, TMPDIR=str(h["base"] / h["a"]))
    proc = subprocess.Popen(["ip", "netns", "exec", h["a"],
                             *hg_command(*toy_run_args(root, "--executor", "ray", "--ray-address", f"{h['ip_a']}:{port}"))],
                            cwd=REPO, env=run_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    killed = []
    deadline = time.time() + 120
    while time.time() < deadline and not killed and proc.poll() is None:
        pids = _pids(h["b"])
        if any(_comm(p).startswith("ray::execute") for p in pids):
            for pid in pids:  # the machine dies: every process of host B at once
                try:
                    os.kill(pid, signal.SIGKILL)
                    killed.append(pid)
                except ProcessLookupError:
                    pass
        time.sleep(0.1)
    out, _ = proc.communicate(timeout=300)
    assert killed, "host B never ran a unit\n" + out
    assert proc.returncode == 0, out
    assert "17 units ran, 0 failed" in out, out
    assert root_digest(root) == expected
    assert len(open_store(root).committed_keys("toy.numbers")) == 8
