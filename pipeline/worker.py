"""Runs one unit wherever the executor put it: in-process, a pool process or a Ray worker.

The payload and the result are frozen records (``pipeline.payload``) sent as JSON strings
(``execute_unit_json``), so the same function serves every executor and nothing but JSON
crosses process boundaries. The worker commits its own output (rename + done record, or
upload + conditional done record on an object store: ``Store.commit``) directly into the
root, so a unit survives the loss of the driver the moment it finishes.
"""

from __future__ import annotations

import hashlib
import json
import os
import resource
import shutil
import socket
import time
import traceback
from functools import lru_cache
from pathlib import Path
from typing import Literal

from homegrasp.schemas.config import HomegraspConfig, config_from_json
from homegrasp.schemas.records import DoneRecord, FailureRecord

from .heap_reuse import keep_freed_memory
from .inputs import StageInputs
from .payload import UnitPayload, UnitResult
from .seeding import unit_rng
from .stage import StageRegistry, UnitContext, UnitRejected, load_registry
from .store import Store, digest_dir, open_store

THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "LP_NUM_THREADS")


def limit_threads() -> None:
    """One compute thread per worker: CoACD (OpenMP) and BLAS would oversubscribe the cores."""
    for name in THREAD_ENV:
        os.environ[name] = "1"


def memory_mb() -> tuple[float, float]:
    """(current, peak) resident set size of this process in MiB (Linux: /proc/self/statm, ru_maxrss KiB)."""
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
        current = pages * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        current = 0.0
    return current, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


@lru_cache(maxsize=4)
def _config(text: str) -> HomegraspConfig:
    return config_from_json(text)


@lru_cache(maxsize=4)
def _registry(module: str, plugins: tuple[str, ...]) -> StageRegistry:
    return load_registry(module, plugins)


_MANIFESTS: dict[tuple[str, str], dict[str, dict[str, str]]] = {}  # (root, manifest path) -> manifest
_MANIFESTS_KEPT = 8


def _manifest(store: Store, rel: str) -> dict[str, dict[str, str]]:
    """The stage's input manifest, by its root-relative path (read from the root, so a worker
    on another node with no access to the driver's files finds it in the object store); read
    once per process and root: its name holds the hash of its content. Shared: never mutate it."""
    if not rel:
        return {}
    key = (store.shared_url, rel)
    if key not in _MANIFESTS:
        text = store.read_text(rel)
        if text is None:
            raise FileNotFoundError(f"input manifest {store.location(rel)} is missing")
        if len(_MANIFESTS) >= _MANIFESTS_KEPT:
            _MANIFESTS.pop(next(iter(_MANIFESTS)))
        _MANIFESTS[key] = json.loads(text)
    return _MANIFESTS[key]


def execute_unit_json(payload_json: str) -> str:
    """``execute_unit`` between JSON strings: what every executor submits."""
    return execute_unit(UnitPayload.model_validate_json(payload_json)).model_dump_json()


def execute_units_json(payloads_json: list[str]) -> list[str]:
    """``execute_unit_json`` of several units in turn (a pool submission of small units)."""
    return [execute_unit_json(p) for p in payloads_json]


def execute_unit(p: UnitPayload) -> UnitResult:
    """Run, retry (bounded) and commit one unit.

    The local copies of input units it read (object-store root) are in use until it
    returns; then the host's input cache is trimmed to ``engine.worker_cache_bytes``."""
    store = open_store(p.root, cache_dir=Path(p.cache_dir))
    try:
        return _execute_unit(p, store)
    finally:
        store.release_inputs()


def _execute_unit(p: UnitPayload, store: Store) -> UnitResult:
    keep_freed_memory()  # once per process: image-sized temporaries reuse their pages
    cache_dir = Path(p.cache_dir)
    stage_name, key, fingerprint = p.stage, p.key, p.fingerprint
    existing = store.read_done(stage_name, key)
    if existing and existing.fingerprint == fingerprint and store.has_unit(stage_name, key, existing):
        return UnitResult(stage=stage_name, key=key, status="skipped")
    try:
        config = _config(p.config)
        stage = _registry(p.registry, p.plugins)[stage_name]
        manifest = _manifest(store, p.manifest)
        store.limit_input_cache(config.engine.worker_cache_bytes)
    except Exception as exc:  # e.g. a worker with other code than the driver: recorded as a failure
        rec = _failure(p, "error", exc, 1)
        store.write_failure(rec)
        return UnitResult(stage=stage_name, key=key, status="failed", kind="error",
                          error=f"worker set-up failed: {rec.exception_type}: {rec.message}", attempts=1)
    inputs = StageInputs(store, stage.inputs, manifest)
    last: FailureRecord | None = None
    for attempt in range(1, p.max_attempts + 1):
        rng, entropy = unit_rng(config.run.seed, stage_name, key)
        tmp = store.new_tmp_dir(stage_name, key)
        ctx = UnitContext(config=config, stage=stage_name, key=key, rng=rng, seed_entropy=entropy, out_dir=tmp,
                          inputs=inputs, cache_dir=cache_dir)
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            stage.run_unit(ctx)
            ctx.count("cpu_s.total", time.process_time() - c0)
            rss, peak = memory_mb()  # the worker's memory after the unit (provenance, not part of any digest)
            ctx.count("worker.rss_mb", rss)
            ctx.count("worker.peak_rss_mb", peak)
            record = DoneRecord(stage=stage_name, key=key, fingerprint=fingerprint, digest=digest_dir(tmp),
                                seed_entropy=list(entropy), counters=dict(sorted(ctx.counters.items())),
                                attempts=attempt, run_id=p.run_id, host=socket.gethostname(),
                                pid=os.getpid(), duration_s=time.perf_counter() - t0)
            status = store.commit(tmp, record)
            if p.failed_before:
                store.clear_failure(stage_name, key)
            return UnitResult(stage=stage_name, key=key, status=status, attempts=attempt,
                              duration_s=record.duration_s, counters=record.counters)
        except UnitRejected as exc:
            shutil.rmtree(tmp, ignore_errors=True)
            last = _failure(p, "rejected", exc, attempt)
            break  # deterministic bad input: retrying cannot help
        except Exception as exc:  # any stage error is recorded as a failure, the run goes on
            shutil.rmtree(tmp, ignore_errors=True)
            last = _failure(p, "error", exc, attempt)
    assert last is not None
    store.write_failure(last)
    return UnitResult(stage=stage_name, key=key, status="failed", kind=last.kind,
                      error=f"{last.exception_type}: {last.message}", attempts=last.attempts)


def _failure(p: UnitPayload, kind: Literal["rejected", "error"], exc: BaseException, attempt: int) -> FailureRecord:
    tb = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    frames = "".join(traceback.format_tb(exc.__traceback__))
    return FailureRecord(stage=p.stage, key=p.key, fingerprint=p.fingerprint, kind=kind,
                         exception_type=type(exc).__name__, message=str(exc)[:2000],
                         traceback_digest=hashlib.sha256(frames.encode()).hexdigest()[:16], traceback=tb[-8000:],
                         attempts=attempt, run_id=p.run_id)


def crashed_failure(stage: str, key: str, fingerprint: str, message: str, attempts: int, run_id: str) -> FailureRecord:
    return FailureRecord(stage=stage, key=key, fingerprint=fingerprint, kind="crashed", exception_type="WorkerCrashed",
                         message=message, attempts=attempts, run_id=run_id)
