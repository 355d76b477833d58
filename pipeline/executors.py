"""Executors: where units run. All share one contract: ``map(payloads) -> iterator of results``.

- ``InProcessExecutor`` (``--workers 1``): runs in the driver process (debuggable).
- ``PoolExecutor`` (``--workers N``): a spawn-context process pool that serves every stage
  of a run (started once, its workers import the stages before the first unit); a killed worker
  breaks the pool, so the pool is rebuilt and the units not yet committed are
  resubmitted (bounded per unit). A worker exits when the driver dies, however it
  dies (``pipeline.worker_lifetime``).
- ``RayExecutor`` (``--executor ray``): Ray tasks with system-failure retries and
  ``ray.wait`` bounding the work in flight; the driver only schedules and records.

Each takes ``UnitPayload`` records and yields ``UnitResult`` records; what crosses to the
worker and back is their JSON (``pipeline.payload``, ``worker.execute_unit_json``), in
process too, so every executor runs the same bytes.
"""

from __future__ import annotations

import importlib
import itertools
import multiprocessing
import os
from collections.abc import Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

from .payload import UnitPayload, UnitResult
from .worker import execute_unit_json, execute_units_json, limit_threads
from .worker_lifetime import exit_with_parent

CHUNK_TARGET_S = 0.05  # a pool submission of small units lasts about this long (seconds)
MAX_CHUNK = 64         # units per pool submission at most


def _crash_result(payload: UnitPayload, message: str, attempts: int) -> UnitResult:
    return UnitResult(stage=payload.stage, key=payload.key, status="crashed", error=message, attempts=attempts)


def _init_pool_worker(driver_pid: int, warm_modules: tuple[str, ...] = ()) -> None:
    """Initializer of every pool worker: one compute thread, exit when the driver dies, and
    import ``warm_modules`` (the stage registry) before the first unit arrives."""
    limit_threads()
    exit_with_parent(driver_pid)
    for module in warm_modules:
        importlib.import_module(module)


class InProcessExecutor:
    name = "inprocess"
    workers = 1

    def map(self, payloads: Iterable[UnitPayload]) -> Iterator[UnitResult]:
        for payload in payloads:
            yield UnitResult.model_validate_json(execute_unit_json(payload.model_dump_json()))

    def close(self) -> None:
        pass


class PoolExecutor:
    """A process pool that lives across the stages of a run (``map`` per stage, ``close`` at
    the end): its workers start, and import ``warm_modules`` (the stage registry), once."""

    name = "local"

    def __init__(self, workers: int, max_crashes: int = 3, in_flight_per_worker: int = 2,
                 warm_modules: tuple[str, ...] = ()):
        self.workers = workers
        self.max_crashes = max_crashes
        self.in_flight_per_worker = in_flight_per_worker
        self.warm_modules = warm_modules
        self._pool: ProcessPoolExecutor | None = None
        self.pools_started = 0

    def _new_pool(self) -> ProcessPoolExecutor:
        self.pools_started += 1
        return ProcessPoolExecutor(max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_init_pool_worker, initargs=(os.getpid(), self.warm_modules))

    def start(self) -> None:
        """Start the workers now (they import ``warm_modules`` while the driver plans)."""
        if self._pool is None:
            self._pool = self._new_pool()
            for _ in range(self.workers):
                self._pool.submit(os.getpid)  # each submit without an idle worker spawns one

    def chunk_size(self, mean_unit_s: float | None) -> int:
        """Units per submission: 1 until units have been timed, then enough to last about
        ``CHUNK_TARGET_S`` (at most ``MAX_CHUNK``), so trivial units do not pay one round trip
        to a worker each while a large unit goes alone."""
        if mean_unit_s is None:
            return 1
        return int(min(MAX_CHUNK, max(1, CHUNK_TARGET_S / max(mean_unit_s, CHUNK_TARGET_S / MAX_CHUNK))))

    def map(self, payloads: Iterable[UnitPayload]) -> Iterator[UnitResult]:
        source = iter(payloads)
        retry: list[UnitPayload] = []  # after a crash: resubmitted one per submission, first
        crashes: dict[UnitPayload, int] = {}
        in_flight: dict[Future, list[UnitPayload]] = {}
        self.start()
        assert self._pool is not None
        limit = self.in_flight_per_worker * self.workers
        mean_s: float | None = None
        while True:
            while len(in_flight) < limit:
                chunk = [retry.pop()] if retry else list(itertools.islice(source, self.chunk_size(mean_s)))
                if not chunk:
                    break
                in_flight[self._pool.submit(execute_units_json, [p.model_dump_json() for p in chunk])] = chunk
            if not in_flight:
                break
            done, _ = wait(in_flight, return_when=FIRST_COMPLETED)
            broken = False
            for fut in done:
                chunk = in_flight.pop(fut)
                try:
                    answers = fut.result()
                except BrokenProcessPool:
                    broken = True
                    for payload in chunk:
                        crashes[payload] = crashes.get(payload, 0) + 1
                        if crashes[payload] >= self.max_crashes:
                            yield _crash_result(payload, "worker process died repeatedly", crashes[payload])
                        else:
                            retry.append(payload)
                    continue
                for text in answers:
                    res = UnitResult.model_validate_json(text)
                    d = res.duration_s or 0.0
                    mean_s = d if mean_s is None else 0.8 * mean_s + 0.2 * d
                    yield res
            if broken:
                # Every unit in flight died with the pool; resubmit them on a new pool, one per
                # submission (so only the unit that kills its worker accumulates crashes).
                # Units that had committed are skipped by the worker (idempotent).
                for _fut, chunk in list(in_flight.items()):
                    for payload in chunk:
                        crashes[payload] = crashes.get(payload, 0) + 1
                        retry.append(payload)
                in_flight.clear()
                self._pool.shutdown(wait=False, cancel_futures=True)
                self._pool = self._new_pool()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class RayExecutor:
    name = "ray"

    def __init__(self, address: str | None, workers: int | None, max_retries: int = 3, tmp_dir: str | None = None,
                 in_flight_per_worker: int = 2):
        import ray

        self._ray = ray
        self._owns = False
        self.in_flight_per_worker = in_flight_per_worker
        env = {name: "1" for name in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "LP_NUM_THREADS")}
        # The driver's HOMEGRASP_* variables (e.g. the cache location) reach the workers.
        env.update({k: v for k, v in os.environ.items() if k.startswith("HOMEGRASP_")})
        runtime_env = {"env_vars": env}
        if not ray.is_initialized():
            if address:
                ray.init(address=address, runtime_env=runtime_env, log_to_driver=False, logging_level="warning")
            else:
                # A private single-node instance on loopback only.
                os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
                kwargs = {"_temp_dir": tmp_dir} if tmp_dir else {}
                ray.init(address="local", num_cpus=workers or os.cpu_count(), include_dashboard=False,
                         _node_ip_address="127.0.0.1", runtime_env=runtime_env, log_to_driver=False,
                         logging_level="warning", **kwargs)
            self._owns = True
        self.workers = int(ray.cluster_resources().get("CPU", 1))
        # num_cpus=1 makes Ray set OMP_NUM_THREADS=1 in the worker (CoACD is OpenMP).
        self._task = ray.remote(num_cpus=1, max_retries=max_retries, retry_exceptions=False)(execute_unit_json)

    def map(self, payloads: Iterable[UnitPayload]) -> Iterator[UnitResult]:
        ray = self._ray
        source = iter(payloads)
        in_flight: dict = {}
        limit = self.in_flight_per_worker * self.workers
        exhausted = False
        while not exhausted or in_flight:
            while not exhausted and len(in_flight) < limit:
                payload = next(source, None)
                if payload is None:
                    exhausted = True
                    break
                in_flight[self._task.remote(payload.model_dump_json())] = payload
            if not in_flight:
                continue
            ready, _ = ray.wait(list(in_flight), num_returns=1)
            for ref in ready:
                payload = in_flight.pop(ref)
                try:
                    yield UnitResult.model_validate_json(ray.get(ref))
                except (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError,
                        ray.exceptions.RayTaskError, ray.exceptions.ObjectLostError) as exc:
                    yield _crash_result(payload, f"{type(exc).__name__}: {exc}"[:500], 1)

    def close(self) -> None:
        if self._owns and self._ray.is_initialized():
            self._ray.shutdown()


def make_executor(kind: str, workers: int | None, ray_address: str | None = None, tmp_dir: str | None = None,
                  in_flight_per_worker: int = 2, warm_modules: tuple[str, ...] = ()):
    """The executor ``kind`` ('local' or 'ray'); at most ``in_flight_per_worker`` units per
    worker process (local) or per cluster CPU (Ray) are submitted at a time; local pool
    workers import ``warm_modules`` when they start."""
    if kind == "ray":
        return RayExecutor(ray_address, workers, tmp_dir=tmp_dir, in_flight_per_worker=in_flight_per_worker)
    if kind != "local":
        raise ValueError(f"unknown executor {kind!r}; allowed: local, ray")
    n = workers or os.cpu_count() or 1
    return InProcessExecutor() if n == 1 else PoolExecutor(n, in_flight_per_worker=in_flight_per_worker,
                                                           warm_modules=warm_modules)
