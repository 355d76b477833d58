"""A Ray cluster with no shared filesystem writing one dataset to a bucket.

The multi-node set-up of tests/test_ray_multinode.py (host A: Ray head, driver and an
S3-compatible server — moto's standalone server as its own process, listening on A's
namespace address; host B: a Ray worker node), minus the shared directory: host B runs in
a private mount namespace where the test's directory (the driver's files, its cache) is
hidden under an empty tmpfs. B's units reach the dataset only through the bucket; the
digest must equal a local run's. Skipped where network namespaces cannot be created.
"""

from __future__ import annotations

import json
import os
import secrets
import subprocess
import sys
import time
from pathlib import Path

import pytest

from homegrasp.pipeline.testing import LocalS3Server

from conftest import REPO, hg_command, hg_env, toy_run_args
from test_ray_multinode import _pids, two_hosts  # noqa: F401 - the two-namespace fixture

pytestmark = [pytest.mark.ray, pytest.mark.slow, pytest.mark.xdist_group("cluster")]
pytest.importorskip("moto.server", reason="moto[server] is not installed (pip install -e '.[test]')")


def test_a_worker_node_without_the_drivers_filesystem_writes_its_units_to_the_bucket(tmp_path, two_hosts,  # noqa: F811
                                                                                         toy_digest):
    h = two_hosts
    expected = toy_digest(8)
    (tmp_path / "driver-only").write_text("host B must not see this file")

    server = LocalS3Server(host=h["ip_a"], port=9000, prefix=["ip", "netns", "exec", h["a"]],
                           log=h["base"] / "moto.log").start()
    try:
        url = server.make_bucket("cluster") + "/dataset"
        token = h["base"] / "auth_token"
        token.write_text(secrets.token_hex(32))
        env = dict(os.environ, RAY_AUTH_TOKEN_PATH=str(token), RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER="1",
                   RAY_USAGE_STATS_ENABLED="0", **server.env())
        ray_bin = str(Path(sys.executable).with_name("ray"))
        port = 26500
        (h["base"] / "a").mkdir()
        (h["base"] / "b").mkdir()
        subprocess.run(["ip", "netns", "exec", h["a"], ray_bin, "start", "--head", f"--node-ip-address={h['ip_a']}",
                        f"--port={port}", f"--temp-dir={h['base'] / 'a'}", "--include-dashboard=false", "--num-cpus=1",
                        "--disable-usage-stats", "--include-log-monitor=false"], env=dict(env, TMPDIR=str(h["base"] / "a")), check=True,
                       capture_output=True, timeout=180)
        # Host B: its own mount namespace with the test directory hidden (the node keeps it).
        join = (f"mount -t tmpfs tmpfs {tmp_path} && test ! -e {tmp_path}/driver-only && exec {ray_bin} start "
                f"--address={h['ip_a']}:{port} --node-ip-address={h['ip_b']} --num-cpus=1 --disable-usage-stats --include-log-monitor=false")
        res = subprocess.run(["ip", "netns", "exec", h["b"], "unshare", "--mount", "--propagation", "private", "sh",
                              "-c", join], env=dict(env, TMPDIR=str(h["base"] / "b")), capture_output=True, text=True,
                             timeout=180)
        assert res.returncode == 0, res.stdout + res.stderr

        # The driver's cache (the units' cache_dir) lies in the directory host B cannot see.
        run_env = hg_env(tmp_path, HOMEGRASP_TOY_UNITS="8", HOMEGRASP_TOY_DELAY_S="1.0",
                         HOMEGRASP_CACHE=str(tmp_path / "cache"))
        run_env.update(env, TMPDIR=str(h["base"] / "a"))
        proc = subprocess.Popen(["ip", "netns", "exec", h["a"],
                                 *hg_command(*toy_run_args(url, "--executor", "ray", "--ray-address",
                                                           f"{h['ip_a']}:{port}"))],
                                cwd=REPO, env=run_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        pids_b: set[int] = set()
        while proc.poll() is None:
            pids_b.update(_pids(h["b"]))
            time.sleep(0.2)
        out = proc.communicate(timeout=60)[0]
        assert proc.returncode == 0, out
        assert "17 units ran, 0 failed" in out, out

        # Read the bucket from inside host A (the server listens on A's namespace address only).
        code = ("import json, sys; from homegrasp.pipeline.store import open_store; s = open_store(sys.argv[1]); "
                "print(json.dumps({'digest': s.dataset_digest()[0], 'pids': [r.pid for st in ('toy.numbers', "
                "'toy.sums') for r in s.done_records(st).values()]}))")
        read = subprocess.run(["ip", "netns", "exec", h["a"], sys.executable, "-c", code, url],
                              env=dict(run_env), capture_output=True, text=True, timeout=120)
        assert read.returncode == 0, read.stderr
        got = json.loads(read.stdout)
        assert got["digest"] == expected
        on_b = [p for p in got["pids"] if p in pids_b]
        assert on_b, f"no unit was committed by a process of host B ({sorted(pids_b)})\n{out}"
        assert len(on_b) < len(got["pids"]), "host A committed nothing: the test would not show two hosts"
    finally:
        server.stop()
