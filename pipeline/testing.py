"""Helpers for tests and benchmarks: run stages in-process through the real engine, the inputs
a unit would be handed, and a local S3-compatible server process.

The caller hands over the stage registry (``tests/stage_runs.py`` binds
``homegrasp.registry.REGISTRY``): ``pipeline`` never imports the registry or a stage."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path
from typing import BinaryIO

from homegrasp.schemas.config import HomegraspConfig

from .engine import Planner, RunReport, run_pipeline
from .inputs import StageInputs
from .stage import StageRegistry
from .store import default_cache_dir, open_store


def run_stages_for_test(root: str | Path, config: HomegraspConfig, stages: list[str] | None = None,
                        workers: int = 1, plugins: tuple[str, ...] = (), cache_dir: Path | None = None, *,
                        registry: StageRegistry) -> RunReport:
    """Run ``stages`` of ``registry`` (default: all, with their inputs already committed) on ``root``,
    in-process, quietly; the cache defaults to the engine's (``HOMEGRASP_CACHE``: the test run's shared cache)."""
    cache = Path(cache_dir) if cache_dir else default_cache_dir()
    return run_pipeline(config, root, registry, stages=stages, executor="local", workers=workers, plugins=plugins,
                        cache_dir=cache, show_progress=False, echo=lambda s: None)


def committed_inputs(root: str | Path, config: HomegraspConfig, stage: str, *,
                     registry: StageRegistry) -> StageInputs:
    """The read-only inputs a unit of ``stage`` would be handed on ``root`` for ``config``:
    the committed upstream units matching the configuration (the engine's own plan)."""
    store = open_store(root)
    plan = Planner(config, store, registry).plan(stage)
    return StageInputs(store, plan.stage.inputs, plan.manifest)


class LocalS3Server:
    """An S3-compatible server for tests and benchmarks: moto's standalone server
    (``python -m moto.server``) as its own process, listening on ``host`` (a loopback
    address, or the address of a network namespace the test made: pass ``prefix`` =
    ``["ip", "netns", "exec", NS]``). ``env()`` is what a client process needs (endpoint,
    dummy credentials, no instance-metadata lookups), so s3fs/botocore never try AWS.

    Use as a context manager; ``stop()`` ends only the process it started.
    """

    def __init__(self, host: str = "127.0.0.1", port: int | None = None, prefix: list[str] | None = None,
                 log: Path | None = None):
        self.host = host
        self.port = port
        self.prefix = list(prefix or [])
        self.log = log
        self._proc: subprocess.Popen | None = None
        self._log_file: BinaryIO | None = None

    @property
    def endpoint(self) -> str:
        return f"http://{self.host}:{self.port}"

    def env(self) -> dict[str, str]:
        return {"AWS_ENDPOINT_URL": self.endpoint, "AWS_ACCESS_KEY_ID": "homegrasp-test",
                "AWS_SECRET_ACCESS_KEY": "homegrasp-test", "AWS_DEFAULT_REGION": "us-east-1",
                "AWS_EC2_METADATA_DISABLED": "true", "AWS_CONFIG_FILE": os.devnull,
                "AWS_SHARED_CREDENTIALS_FILE": os.devnull}

    def start(self, timeout_s: float = 60.0) -> LocalS3Server:

        if self.port is None:
            with socket.socket() as s:
                s.bind((self.host, 0))
                self.port = s.getsockname()[1]
        self._log_file = open(self.log, "ab") if self.log else None  # closed in stop()
        proc = subprocess.Popen([*self.prefix, sys.executable, "-m", "moto.server", "-H", self.host,
                                 "-p", str(self.port)], stdout=self._log_file or subprocess.DEVNULL,
                                stderr=subprocess.STDOUT)
        self._proc = proc
        deadline = time.time() + timeout_s
        while True:
            if proc.poll() is not None:
                raise RuntimeError(f"the S3 server exited with {proc.returncode} (log: {self.log})")
            try:
                if self.prefix:
                    probe = subprocess.run([*self.prefix, sys.executable, "-c",
                                            f"import urllib.request; urllib.request.urlopen('{self.endpoint}/', timeout=2)"],
                                           capture_output=True, timeout=10)
                    if probe.returncode == 0:
                        return self
                else:
                    urllib.request.urlopen(f"{self.endpoint}/", timeout=2)
                    return self
            except OSError:
                pass
            if time.time() > deadline:
                self.stop()
                raise RuntimeError(f"the S3 server did not answer on {self.endpoint} within {timeout_s} s")
            time.sleep(0.2)

    def make_bucket(self, name: str) -> str:
        """Create bucket ``name`` (from this process, or inside the namespace); returns ``s3://name``."""

        code = (f"import boto3; boto3.client('s3', endpoint_url={self.endpoint!r}, region_name='us-east-1', "
                "aws_access_key_id='homegrasp-test', aws_secret_access_key='homegrasp-test')"
                f".create_bucket(Bucket={name!r})")
        subprocess.run([*self.prefix, sys.executable, "-c", code], check=True, capture_output=True, timeout=60)
        return f"s3://{name}"

    def stop(self) -> None:
        if self._proc is not None and self._proc.poll() is None:
            self._proc.terminate()
            try:
                self._proc.wait(timeout=10)
            except subprocess.TimeoutExpired:  # a server that ignores SIGTERM is killed
                self._proc.kill()
                self._proc.wait()
        if self._log_file is not None:
            self._log_file.close()
            self._log_file = None
        self._proc = None

    def __enter__(self) -> LocalS3Server:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
