"""The engine: builds the stage DAG, works out what is already done, runs the rest.

Fingerprints (what makes a unit "done for this configuration"):

    stage_fp = sha256(stage name, stage version, schema version, master seed,
                      the stage's config sections)
    unit_fp  = sha256(stage_fp, unit key, digests of the committed input units it reads)

so changing a config field invalidates exactly the stages that depend on it and,
through the input digests, their downstream units; nothing else is recomputed.
Stages run in topological order; a stage starts when its inputs have settled.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import time
import uuid
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

import zarr

from homegrasp import schemas
from homegrasp.pipeline.io.robot_description import gripper_identity
from homegrasp.schemas.config import HomegraspConfig, section_fingerprint
from homegrasp.schemas.gripper import RobotGripperSpec
from homegrasp.schemas.records import RootAttrs

from . import __version__
from .executors import PoolExecutor, make_executor
from .inputs import StageInputs
from .payload import UnitPayload
from .progress import Progress
from .scheduling import Schedule, estimate_costs, largest_first
from .stage import Stage, StageRegistry
from .store import META, Store, default_cache_dir, open_store
from .store.records import DoneEntry
from .worker import crashed_failure


def topo_order(stages: Mapping[str, Stage], wanted: list[str] | None = None) -> list[str]:
    """Stages in dependency order: ``wanted`` (default all) and everything they need."""
    order: list[str] = []
    state: dict[str, int] = {}

    def visit(name: str, chain: tuple[str, ...]) -> None:
        if state.get(name) == 2:
            return
        if state.get(name) == 1:
            raise ValueError(f"stage cycle: {' -> '.join(chain + (name,))}")
        if name not in stages:
            raise ValueError(f"stage {chain[-1]!r} needs unknown stage {name!r}")
        state[name] = 1
        for dep in stages[name].inputs:
            visit(dep, chain + (name,))
        state[name] = 2
        order.append(name)

    for name in wanted if wanted is not None else stages:
        if name not in stages:
            raise ValueError(f"unknown stage {name!r}; known: {sorted(stages)}")
        visit(name, ())
    return order


class IncompleteInputs(RuntimeError):
    """A selected stage's upstream stage was not selected and is not complete."""


def _sha(payload: object) -> str:
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def stage_fingerprint(stage: Stage, config: HomegraspConfig) -> str:
    # a gripper from a robot description counts by its content, not by where it was found
    replace = {"gripper": gripper_identity(config.gripper)} \
        if isinstance(config.gripper, RobotGripperSpec) and "gripper" in stage.config_sections else None
    return _sha({"stage": stage.name, "version": stage.version, "schema": schemas.SCHEMA_VERSION,
                 "seed": config.run.seed, "config": section_fingerprint(config, stage.config_sections, replace)})


@dataclass
class StagePlan:
    stage: Stage
    stage_fp: str
    keys: list[str]
    expected: dict[str, str] = field(default_factory=dict)   # key -> unit fingerprint
    manifest: dict[str, dict[str, str]] = field(default_factory=dict)  # inputs: stage -> {key: digest}

    def current(self, store: Store, index: Mapping[str, DoneEntry] | None = None) -> dict[str, str]:
        """Committed units matching this configuration: key -> output digest (from ``index``,
        the stage's ``done_index``, when the caller has read it already)."""
        index = store.done_index(self.stage.name) if index is None else index
        return {k: index[k].digest for k in self.keys if k in index and index[k].fingerprint == self.expected[k]}

    def schedule(self, todo: list[str], config: HomegraspConfig, store: Store,
                 index: Mapping[str, DoneEntry] | None = None) -> Schedule:
        """The dispatch order of ``todo``: largest first, from the recorded costs of earlier
        runs (done records of any fingerprint) and the stage's estimate (``pipeline.scheduling``).
        ``index``: the stage's ``done_index`` when the caller has read it already."""
        index = store.done_index(self.stage.name) if index is None else index
        recorded = {k: index[k].duration_s for k in todo if k in index and index[k].duration_s > 0}
        try:
            estimated = estimate_costs(self.stage, config, todo, StageInputs(store, self.stage.inputs, self.manifest))
        finally:
            store.release_inputs()
        return largest_first(todo, estimated, recorded)


class Planner:
    """Computes expected fingerprints stage by stage from the store's done records."""

    def __init__(self, config: HomegraspConfig, store: Store, stages: Mapping[str, Stage]):
        self.config = config
        self.store = store
        self.stages = stages
        self.current: dict[str, dict[str, str]] = {}

    def plan(self, name: str) -> StagePlan:
        stage = self.stages[name]
        for dep in stage.inputs:
            if dep not in self.current:
                self.current[dep] = self.plan(dep).current(self.store)
        manifest = {dep: self.current[dep] for dep in stage.inputs}
        sfp = stage_fingerprint(stage, self.config)
        inputs_digest = _sha(manifest)
        keys = list(stage.list_units(self.config))
        if len(set(keys)) != len(keys):
            raise ValueError(f"stage {name} lists duplicate unit keys")
        unit_inputs = stage.unit_inputs
        salts = stage.unit_salts(self.config) if stage.unit_salts else {}
        expected = {}
        for k in keys:
            basis: list[object]
            if unit_inputs is None:
                basis = [sfp, k, inputs_digest]
            else:
                basis = [sfp, k, {dep: {uk: manifest[dep].get(uk) for uk in ks}
                                  for dep, ks in unit_inputs(self.config, k).items()}]
            if k in salts:
                basis.append(salts[k])
            expected[k] = _sha(basis)
        return StagePlan(stage=stage, stage_fp=sfp, keys=keys, expected=expected, manifest=manifest)

    def settle(self, name: str, plan: StagePlan | None = None) -> None:
        """Re-read a stage's committed units after it ran (against ``plan``, the stage's plan of
        this run when given: its fingerprints do not change while it runs)."""
        self.current[name] = (plan or self.plan(name)).current(self.store)


@dataclass
class StageReport:
    name: str
    total: int
    skipped: int
    ran: int = 0
    failed: int = 0
    seconds: float = 0.0
    counters: dict[str, float] = field(default_factory=dict)


@dataclass
class RunReport:
    run_id: str
    stages: list[StageReport]
    seconds: float

    @property
    def failed(self) -> int:
        return sum(s.failed for s in self.stages)

    @property
    def ran(self) -> int:
        return sum(s.ran for s in self.stages)


def dependency_versions() -> dict[str, str]:
    out = {"python": sys.version.split()[0]}
    for dist in ("numpy", "scipy", "pybullet", "trimesh", "coacd", "python-fcl", "zarr", "ray", "opencv-python-headless",
                 "pydantic", "shapely", "manifold3d"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "missing"
    return out


def write_root_attrs(store: Store, config: HomegraspConfig, stage_names: list[str]) -> None:
    attrs = RootAttrs(schema_version=schemas.SCHEMA_VERSION, software_version=__version__,
                      master_seed=config.run.seed, config=config.model_dump(mode="json"),
                      dependency_versions=dependency_versions(), stages=stage_names)
    group = zarr.open_group(store.url, mode="a", zarr_format=3)
    group.attrs.put(attrs.model_dump(mode="json"))
    for name in stage_names:
        if name not in group:
            group.create_group(name, attributes={"stage": name})


class RunLog:
    """The JSON-lines log of one run (``_homegrasp/logs/<run_id>.jsonl``), written by the driver only.

    Where the lines go is the store's (``Store.open_log``): a local root appends them; an
    object-store root (no appends) uploads the whole log at every ``flush`` (end of each
    stage) and at ``close``."""

    def __init__(self, store: Store, run_id: str):
        self._sink = store.open_log(f"{META}/logs/{run_id}.jsonl")

    def event(self, kind: str, **fields) -> None:
        self._sink.write(json.dumps({"t": round(time.time(), 3), "event": kind, **fields}, sort_keys=True) + "\n")

    def flush(self) -> None:
        self._sink.flush()

    def close(self) -> None:
        self._sink.close()


def new_run_id() -> str:
    return time.strftime("%Y%m%dT%H%M%SZ", time.gmtime()) + f"-{os.getpid()}-{uuid.uuid4().hex[:6]}"


def _check_inputs_complete(planner: Planner, name: str, selected: list[str]) -> None:
    """Raise ``IncompleteInputs`` when an input stage of ``name`` is not ``selected`` and has
    units that were never run for this configuration (units that failed count as settled)."""
    store = planner.store
    for dep in planner.stages[name].inputs:
        if dep in selected:
            continue
        dep_plan = planner.plan(dep)
        missing = len(dep_plan.keys) - len(dep_plan.current(store))
        missing -= len(set(store.failures(dep)) & set(dep_plan.keys))
        if missing > 0:
            raise IncompleteInputs(f"stage {name} needs {dep}, which has {missing} units not yet run for "
                                   f"this configuration; include it in --stages or run without --stages")


@dataclass(frozen=True)
class UnitPlan:
    """What a run would do with one unit: ``action`` is "run" (never committed), "redo"
    (committed for another fingerprint: config, stage version or inputs changed), "retry"
    (failed before) or "skip" (committed for this configuration); ``reason`` says why."""

    key: str
    action: str
    reason: str


@dataclass
class StageDryRun:
    name: str
    units: list[UnitPlan]
    pending_inputs: dict[str, int] = field(default_factory=dict)  # input stage -> units it has still to run

    def count(self, action: str) -> int:
        return sum(u.action == action for u in self.units)


def plan_run(config: HomegraspConfig, root: str | Path, registry: StageRegistry, *,
             stages: list[str] | None = None, plugins: tuple[str, ...] = ()) -> list[StageDryRun]:
    """What ``run_pipeline`` with the same arguments would do, from the same ``Planner``
    fingerprints, without writing anything (no lock, root attributes, log or cache).

    Every stage is planned against the units committed now: a stage whose inputs still have
    units to run lists them in ``pending_inputs`` (its units that read them are redone once
    they commit with new outputs)."""
    plugins = tuple(str(Path(p).resolve()) for p in plugins)
    all_stages = registry.with_plugins(plugins)
    order = topo_order(all_stages, list(stages) if stages else None)
    selected = order if not stages else [s for s in order if s in set(stages)]
    store = open_store(root)
    planner = Planner(config, store, all_stages)
    to_run: dict[str, int] = {}
    out: list[StageDryRun] = []
    for name in selected:
        _check_inputs_complete(planner, name, selected)
        plan = planner.plan(name)
        done = store.done_index(name)
        current = plan.current(store, done)
        failures = store.failures(name)
        units = []
        for k in plan.keys:
            if k in current:
                units.append(UnitPlan(k, "skip", "committed"))
            elif k in failures:
                f = failures[k]
                first = f.message.splitlines()[0] if f.message else ""
                units.append(UnitPlan(k, "retry", f"failed before [{f.kind}] {f.exception_type}: {first}"[:200]))
            elif k in done:
                units.append(UnitPlan(k, "redo", "fingerprint changed (config, stage version or inputs)"))
            else:
                units.append(UnitPlan(k, "run", "not committed"))
        rep = StageDryRun(name=name, units=units,
                          pending_inputs={d: to_run[d] for d in all_stages[name].inputs if to_run.get(d)})
        to_run[name] = len(units) - rep.count("skip")
        out.append(rep)
    return out


def run_pipeline(config: HomegraspConfig, root: str | Path, registry: StageRegistry, *,
                 stages: list[str] | None = None,
                 executor: str = "local", workers: int | None = None, ray_address: str | None = None,
                 plugins: tuple[str, ...] = (), cache_dir: Path | None = None, show_progress: bool | None = None,
                 echo: Callable[[str], None] = print) -> RunReport:
    """Run the selected stages (default: all) of ``registry`` (plus the stages of the
    ``plugins`` files) on ``root``; return what happened."""
    plugins = tuple(str(Path(p).resolve()) for p in plugins)
    all_stages = registry.with_plugins(plugins)
    order = topo_order(all_stages, list(stages) if stages else None)
    selected = order if not stages else [s for s in order if s in set(stages)]
    cache = Path(cache_dir) if cache_dir else default_cache_dir()
    store = open_store(root, cache_dir=cache)
    store.check_writable(one_process=executor == "local" and (workers or os.cpu_count() or 1) <= 1)
    run_id = new_run_id()
    cache.mkdir(parents=True, exist_ok=True)
    lock = store.lock(run_id, config.engine.lock_stale_after_s, config.engine.heartbeat_s)
    lock.acquire()
    t_run = time.perf_counter()
    log = RunLog(store, run_id)
    reports: list[StageReport] = []
    ex = None
    try:
        if lock.took_over_from is not None:
            echo(f"took over a stale lock of run {lock.took_over_from.run_id} (pid {lock.took_over_from.pid})")
            log.event("lock_takeover", previous=lock.took_over_from.model_dump())
        write_root_attrs(store, config, order)
        log.event("run_start", run_id=run_id, stages=selected, executor=executor, workers=workers,
                  config=config.model_dump(mode="json"))
        planner = Planner(config, store, all_stages)
        for name in selected:
            _check_inputs_complete(planner, name, selected)
            plan = planner.plan(name)
            index = store.done_index(name)
            current = plan.current(store, index)
            todo = [k for k in plan.keys if k not in current]
            rep = StageReport(name=name, total=len(plan.keys), skipped=len(plan.keys) - len(todo))
            reports.append(rep)
            log.event("stage_start", stage=name, units=len(plan.keys), todo=len(todo), stage_fp=plan.stage_fp)
            if not todo:
                store.save_done_index(name)
                echo(f"{name}: all {len(plan.keys)} units already done")
                continue
            if ex is None:
                # One executor for the whole run: its workers start (and import the stages)
                # while the driver plans this stage, and serve every later stage.
                ex = make_executor(executor, workers, ray_address,
                                   in_flight_per_worker=config.engine.max_in_flight_per_worker,
                                   warm_modules=(registry.module,))
                if isinstance(ex, PoolExecutor):
                    ex.start()
            removed = store.clean_tmp(name)
            if removed:
                log.event("gc", stage=name, attempts_removed=removed)
            manifest_rel = f"{META}/manifests/{name}.{_sha(plan.manifest)[:20]}.json"
            if store.read_text(manifest_rel) is None:
                store.write_json(manifest_rel, plan.manifest)
            schedule = plan.schedule(todo, config, store, index)
            del index, current  # the driver's memory: only what it dispatches from
            log.event("schedule", stage=name, basis=schedule.basis, head=schedule.head())
            config_json, shared_url, cache_str = config.to_json(), store.shared_url, str(cache.resolve())
            failed_before = set(store.list_names(f"{META}/failures/{name}"))
            # Built as the executor takes them: the driver never holds every payload at once.
            payloads = (UnitPayload(root=shared_url, stage=name, key=k, fingerprint=plan.expected[k],
                                    config=config_json, manifest=manifest_rel, registry=registry.module,
                                    plugins=plugins, cache_dir=cache_str, run_id=run_id,
                                    max_attempts=config.engine.max_attempts, failed_before=k in failed_before)
                        for k in schedule.keys)
            t0 = time.perf_counter()
            with Progress(name, len(todo), show_progress, echo) as bar:
                for res in ex.map(payloads):
                    failed = res.status in ("failed", "crashed")
                    if res.status == "crashed":
                        store.write_failure(crashed_failure(name, res.key, plan.expected[res.key], res.error,
                                                            res.attempts or 1, run_id))
                    if failed:
                        rep.failed += 1
                        bar.note(f"{name}/{res.key} failed: {res.error}")
                    else:
                        rep.ran += 1
                        for c, v in (res.counters or {}).items():
                            rep.counters[c] = rep.counters.get(c, 0) + v
                    log.event("unit", stage=name, key=res.key, status=res.status, attempts=res.attempts,
                              duration_s=res.duration_s, counters=res.counters, error=res.error or None)
                    bar.advance(failed=failed)
            rep.seconds = time.perf_counter() - t0
            planner.settle(name, plan)
            store.save_done_index(name)
            store.clean_tmp(name)
            log.event("stage_end", stage=name, ran=rep.ran, failed=rep.failed, seconds=round(rep.seconds, 3),
                      counters=rep.counters)
            log.flush()
        report = RunReport(run_id=run_id, stages=reports, seconds=time.perf_counter() - t_run)
        if lock.beat_errors:  # the lock may have looked stale to another run meanwhile
            echo(f"warning: {lock.beat_errors} lock heartbeat(s) failed (last: {lock.last_beat_error})")
            log.event("lock_heartbeat_errors", count=lock.beat_errors, last=lock.last_beat_error)
        log.event("run_end", ran=report.ran, failed=report.failed, seconds=round(report.seconds, 3))
        if report.ran == 0 and report.failed == 0:
            echo("nothing to do: every unit is already committed")
        return report
    finally:
        if ex is not None:
            ex.close()
        log.close()
        lock.release()
