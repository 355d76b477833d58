"""The Ray executor on a real single-node cluster that this test starts (loopback only).

The cluster is started with ``ray start --head`` bound to 127.0.0.1, with its temp
dir, auth token and TMPDIR inside a private directory; one Ray worker process is
SIGKILLed mid-run; the digest must equal a local run's. Only the processes this
test started are stopped, by pid.
"""

from __future__ import annotations

import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil
import pytest

from homegrasp.pipeline.store import open_store

from conftest import REPO, hg_command, hg_env, root_digest, toy_run_args

pytestmark = [pytest.mark.ray, pytest.mark.slow, pytest.mark.xdist_group("cluster")]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _cluster_processes(marker: str) -> list[psutil.Process]:
    roots = []
    for p in psutil.process_iter(["cmdline"]):
        try:
            if any(marker in c for c in (p.info["cmdline"] or [])):
                roots.append(p)
        except psutil.Error:
            continue
    procs = {p.pid: p for p in roots}
    for p in roots:
        try:
            procs.update({c.pid: c for c in p.children(recursive=True)})
        except psutil.Error:
            continue
    return list(procs.values())


@pytest.fixture
def ray_cluster():
    # Unix socket paths are limited to ~107 bytes: keep the directory short.
    base = Path(tempfile.mkdtemp(prefix="hgray"))
    token = base / "auth_token"
    token.write_text(secrets.token_hex(32))
    env = dict(os.environ, RAY_AUTH_TOKEN_PATH=str(token), TMPDIR=str(base), RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER="0",
               RAY_USAGE_STATS_ENABLED="0")
    port = _free_port()
    ray_bin = str(Path(sys.executable).with_name("ray"))
    subprocess.run([ray_bin, "start", "--head", "--node-ip-address=127.0.0.1", f"--port={port}",
                    f"--temp-dir={base / 'r'}", "--num-cpus=2", "--include-dashboard=false", "--disable-usage-stats", "--include-log-monitor=false"],
                   env=env, check=True, capture_output=True, timeout=120)
    try:
        yield {"address": f"127.0.0.1:{port}", "env": env, "marker": str(base)}
    finally:
        procs = _cluster_processes(str(base))
        for p in procs:
            try:
                p.send_signal(signal.SIGTERM)
            except psutil.Error:
                pass
        _, alive = psutil.wait_procs(procs, timeout=10)
        for p in alive:
            try:
                p.kill()
            except psutil.Error:
                pass
        shutil.rmtree(base, ignore_errors=True)


def _listening_addresses(procs: list[psutil.Process]) -> set[str]:
    out = set()
    for p in procs:
        try:
            for c in p.net_connections(kind="inet"):
                if c.status == psutil.CONN_LISTEN:
                    out.add(c.laddr.ip)
        except psutil.Error:
            continue
    return out


def test_ray_cluster_run_survives_a_killed_worker(tmp_path, ray_cluster, toy_digest):
    expected = toy_digest(8)

    # The cluster listens on loopback only.
    addrs = _listening_addresses(_cluster_processes(ray_cluster["marker"]))
    assert addrs and all(a.removeprefix("::ffff:").startswith("127.") or a == "::1" for a in addrs), addrs

    root = tmp_path / "ray"
    env = hg_env(tmp_path, HOMEGRASP_TOY_UNITS="8", HOMEGRASP_TOY_DELAY_S="0.8")
    env.update({k: v for k, v in ray_cluster["env"].items() if k.startswith("RAY_") or k == "TMPDIR"})
    proc = subprocess.Popen(hg_command(*toy_run_args(root, "--executor", "ray", "--ray-address",
                                                      ray_cluster["address"])),
                            cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    killed = None
    deadline = time.time() + 120
    while time.time() < deadline and killed is None and proc.poll() is None:
        for p in _cluster_processes(ray_cluster["marker"]):
            try:
                if "execute_unit" in " ".join(p.cmdline()) or p.name().startswith("ray::execute_unit"):
                    p.kill()
                    killed = p.pid
                    break
            except psutil.Error:
                continue
        time.sleep(0.2)
    out, _ = proc.communicate(timeout=300)
    assert killed is not None, "no Ray worker running a unit was found to kill\n" + out
    assert proc.returncode == 0, out
    assert "17 units ran, 0 failed" in out, out
    assert root_digest(root) == expected
    assert len(open_store(root).committed_keys("toy.numbers")) == 8
