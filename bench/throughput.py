"""Throughput of ``scenes.simulate`` at thesis scale (issue 14): cost, scaling, worker memory.

The workload is the domestic configuration (``--preset domestic``: 300 grasps per object,
12 orientations, 640×480 images, λ_o / λ_i from the furniture) on the built-in object sets
(procedural household, blocks, pybullet household; ``--max-per-set`` each) plus the
OCRTOC meshes of ``../shared/data/objects/ocrtoc`` when present, and procedural tables
and shelves. The input stages (``objects.prepare``, ``objects.grasps``,
``furniture.annotate``) are built once by the real engine (kept with ``--data DIR``);
every measured run copies that root and runs ``scenes.simulate`` through
``homegrasp run`` in a subprocess.

Parts (``--part``):

- ``cost``: one run with ``--workers 1`` (the worker is the CLI process). From the done
  records: CPU-seconds per image and per scene by step (``cpu_s.*`` counters: process CPU
  time, so another load on the machine does not inflate them much), tested orientations
  per CPU-second, physics trials and their mean CPU cost, worlds built, the worker's peak
  RSS, and the projected core-hours for 542,055 images (the thesis's dataset).
- ``floor``: the cost part's scenes run in this process with pybullet's ``stepSimulation``
  (grasp trials, ``BoundCalls.step``) and ``getCameraImage`` (renders, the world's
  ``camera_image``: the call plus ~0.3 ms reshaping its buffers) timed: what the engine itself
  costs per image, below which no change of our code can go with the labels and images unchanged.
  Only these two calls (and ``PhysicsWorld.step``, the drop's and the trial worlds' settling,
  engine steps the bytes fix as much as the trials': ``floor_with_settling_*``) are timed in that
  run, so the stage's own counters of the same process give ``floor_ratio_in_process``. A second run times every pybullet call
  (``pybullet_all_cpu_s_per_image``, by function): the engine work our code asks for beyond the
  floor (contact queries, ray tests, loading bodies, restoring states, the drop's own steps). With ``cost``: ``floor_ratio`` = the cost part's
  CPU-s per image over the floor's (issue 21 item 7: ≤ 1.25), and ``engine_ratio`` = the same over
  all pybullet CPU per image (the drop's steps, contact queries, loading, ... as well).
- ``scaling``: the same scenes with 1 and 2 local workers and a private Ray instance of 2
  CPUs: wall-clock throughput of the stage (images/s, from the run log), efficiency =
  throughput_k / (k × throughput_1), the per-unit overhead of each executor
  ((k × stage wall − Σ unit durations) / units) and the load average before/after.
  ``--scaling-cheap`` runs it on the memory part's cheap scenes instead (many small units:
  the engine's overhead and load balance rather than a few long domestic units).
- ``memory``: peak RSS of a worker against the images of its unit: for each count of
  ``--memory-images`` (25,50,100,200) one unit of one domestic scene with that many 640×480
  images (``render.min_images``; ≤ 3 objects, 5 grasps each, so the images dominate), each in
  its own ``--workers 1`` process (its ``worker.peak_rss_mb``); the least-squares slope in MB
  per image (the unit's largest scene's clean depth, 1.2 MB per image, is all that grows).
- ``leak``: ``--leak-scenes`` cheap scenes (one unit each; 160×120 images, ≤ 4 objects, few grasps)
  in one worker process; its RSS after each unit, first tenth vs last tenth (flat = ±10 %).

Prints JSON and one summary line; writes JSON to ``--out``
(default ``bench/results/throughput.json``).

    OMP_NUM_THREADS=1 .venv/bin/python bench/throughput.py [--part all|cost|floor|scaling|memory|leak] [--scenes 8]
        [--scaling-scenes 8] [--scaling-cheap] [--memory-images 25,50,100,200] [--leak-scenes 200] [--max-per-set 6]
        [--data DIR] [--no-ocrtoc] [--no-ray]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import secrets
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import numpy as np
import yaml
from scipy.stats import spearmanr

REPO = Path(__file__).resolve().parents[1]
sys.path.append(str(REPO))  # for ``bench.*``; ``homegrasp`` comes from the installed package (or PYTHONPATH)

from bench.grasp_scenes import OCRTOC_DIR, build_dataset, mesh_manifests  # noqa: E402
from homegrasp.pipeline.scheduling import makespan  # noqa: E402
from homegrasp.pipeline.store import LocalStore  # noqa: E402
from homegrasp.schemas.config import load_config  # noqa: E402
from homegrasp.stages.scenes.scene_simulation import STEPS, list_units  # noqa: E402

STAGE = "scenes.simulate"
THESIS_IMAGES = 542_055
BUILTIN_SETS = ["procedural-household", "blocks", "pybullet-household"]
# The leak part's scenes: small images, at most 4 objects, few grasps, so 200 scenes take minutes.
LEAK_OVERRIDES = {"render": {"width": 160, "height": 120, "fx": 155.1, "fy": 155.2, "cx": 82.8, "cy": 58.8,
                               "min_images": 2},
                    "grasp_test": {"max_grasps_per_object": 6}, "drop": {"max_objects": 4}}


def overrides(manifest_dir: Path, max_per_set: int, ocrtoc: bool, scenes: int, tables: int, shelves: int,
              scene_extra: dict | None = None) -> dict:
    """Config overrides over ``--preset domestic`` for the benchmark's workload."""
    sets = list(BUILTIN_SETS)
    if ocrtoc and OCRTOC_DIR.is_dir():
        sets += [p for p in mesh_manifests(manifest_dir) if Path(p).stem == "bench-ocrtoc"]
    scenes_cfg: dict = {"scenes_per_split": {"train": scenes, "val": 0, "test": 0}, "scenes_per_shard": 1}
    for k, v in (scene_extra or {}).items():
        scenes_cfg[k] = v
    return {"objects": {"sets": sets, "max_per_set": max_per_set, "select": None},
            "furniture": {"n_tables": tables, "n_shelves": shelves}, "scenes": scenes_cfg}


def _env(tmp: Path) -> dict[str, str]:
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER="0",
               HOMEGRASP_CACHE=str(tmp / "cache"))
    # Ray's session files and token stay in a private directory, removed at the end (directly
    # under the system temp dir: Unix socket paths are limited to ~107 bytes).
    ray_tmp = Path(tempfile.mkdtemp(prefix="hgray"))
    token = ray_tmp / "auth_token"
    token.write_text(secrets.token_hex(32))
    env.update(TMPDIR=str(ray_tmp), RAY_AUTH_TOKEN_PATH=str(token), RAY_USAGE_STATS_ENABLED="0")
    return env


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def _fresh_root(inputs_root: Path, work: Path, name: str, over: dict) -> tuple[Path, Path]:
    """A fresh copy ``work/name`` of the inputs root and the run's config file ``work/name.yaml``."""
    root = work / name
    if root.exists():
        shutil.rmtree(root)
    shutil.copytree(inputs_root, root, symlinks=True)
    cfg_path = work / f"{name}.yaml"
    cfg_path.write_text(yaml.safe_dump(over))
    return root, cfg_path


def run_scenes(inputs_root: Path, work: Path, name: str, over: dict, flags: list[str], env: dict) -> dict:
    """Copy the inputs root, run ``scenes.simulate`` on it in a subprocess; return its records."""
    root, cfg_path = _fresh_root(inputs_root, work, name, over)
    cmd = [sys.executable, "-m", "homegrasp.cli", "run", "--preset", "domestic", "--config", str(cfg_path),
           "--split", "train", "--out", str(root), "--stages", STAGE, *flags]
    load0 = _load()
    t0 = time.perf_counter()
    # cwd outside the repository: ``python -m`` puts the cwd first on sys.path.
    proc = subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    store = LocalStore(root)
    records = store.done_records(STAGE) if store.exists() else {}
    # Exit 1 with committed units: some scenes could not be built (e.g. every dropped object
    # removed), a property of the drawn scene, not an error of the run; they are counted.
    if proc.returncode not in (0, 1) or not records:
        raise RuntimeError(f"{' '.join(cmd)} exited {proc.returncode}:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    failed = [line.split(" failed: ", 1)[0].split("/", 1)[-1] for line in proc.stdout.splitlines()
              if line.startswith(f"{STAGE}/") and " failed: " in line]
    stage_s, schedule = None, None
    for log in sorted((store.meta / "logs").glob("*.jsonl")):
        for line in log.read_text().splitlines():
            ev = json.loads(line)
            if ev.get("event") == "stage_end" and ev.get("stage") == STAGE:
                stage_s = float(ev["seconds"])
            if ev.get("event") == "schedule" and ev.get("stage") == STAGE:
                schedule = ev
    digest, n_units = store.dataset_digest([STAGE])
    return {"root": root, "records": records, "units_failed": sorted(failed), "wall_s": wall, "stage_s": stage_s, "load_before": load0,
            "load_after": _load(), "digest": digest, "units": n_units, "schedule": schedule,
            "listing": list_units(load_config("domestic", overrides={**over, "run": {"split": "train"}}))}


def _sum(records, key: str) -> float:
    return float(sum(r.counters.get(key, 0.0) for r in records.values()))


def cost_summary(run: dict) -> dict:
    recs = run["records"]
    images, scenes = _sum(recs, "images"), _sum(recs, "scenes")
    cpu_total = _sum(recs, "cpu_s.total")
    by_step = {s: _sum(recs, f"cpu_s.{s}") for s in STEPS}
    by_step["other"] = cpu_total - sum(by_step.values())
    gt = {k.removeprefix("grasp_test."): _sum(recs, k) for r in recs.values() for k in r.counters
          if k.startswith("grasp_test.")}
    orient_all = gt.get("too_wide", 0) + gt.get("prefiltered", 0) + gt.get("physics_trials", 0)
    tested = gt.get("prefiltered", 0) + gt.get("physics_trials", 0)
    trials = gt.get("physics_trials", 0)
    per_image = cpu_total / images if images else None
    rss: dict[int, float] = {}
    for r in recs.values():
        rss[r.pid] = max(rss.get(r.pid, 0.0), r.counters.get("worker.peak_rss_mb", 0.0))
    return {
        "scenes": int(scenes), "images": int(images), "units": len(recs), "units_failed": run.get("units_failed", []),
        "grasp_records": int(_sum(recs, "grasp_records")), "visible_grasps": int(_sum(recs, "visible_grasps")),
        "cpu_s_total": round(cpu_total, 2),
        "cpu_s_per_image": round(per_image, 4) if per_image else None,
        "cpu_s_per_image_by_step": {k: round(v / images, 4) for k, v in by_step.items()} if images else {},
        "cpu_s_per_scene_by_step": {k: round(v / scenes, 3) for k, v in by_step.items()} if scenes else {},
        "share_by_step": {k: round(v / cpu_total, 3) for k, v in by_step.items()} if cpu_total else {},
        "orientations_per_cpu_s": round(orient_all / cpu_total, 1) if cpu_total else None,
        "tested_orientations_per_cpu_s": round(tested / cpu_total, 1) if cpu_total else None,
        "grasp_test_counters": {k: int(v) for k, v in sorted(gt.items())},
        "physics_trials": int(trials),
        "physics_trial_mean_ms": round(1000 * by_step["physics"] / trials, 2) if trials else None,
        "worlds_built": int(gt.get("worlds_built", 0)),
        "peak_rss_mb_per_worker": {str(pid): round(v, 1) for pid, v in sorted(rss.items())},
        "projected_core_hours_542055_images": round(per_image * THESIS_IMAGES / 3600, 1) if per_image else None,
        "digest": run["digest"], "unit_digests": {k: r.digest for k, r in sorted(recs.items())},
        "wall_s": round(run["wall_s"], 1), "load_before": run["load_before"],
        "load_after": run["load_after"],
    }


def bench_cost(inputs_root: Path, work: Path, over: dict, env: dict) -> dict:
    return cost_summary(run_scenes(inputs_root, work, "cost", over, ["--workers", "1"], env))


def makespan_model(run: dict, k: int) -> dict:
    """The schedule against the measured unit costs: the planned order (the run log's
    ``schedule``: estimated costs), each unit's measured CPU-s (``cpu_s.total``) and wall
    seconds, and the makespan of ``k`` workers taking units in the planned order vs the
    listing order, both from the measured wall seconds (what the order alone does, without
    other load or overhead), with the lower bound max(largest unit, total / k)."""
    recs = run["records"]
    sched = run["schedule"] or {}
    planned = [key for key, _ in sched.get("head", [])] or list(run["listing"])
    wall = {key: r.duration_s for key, r in recs.items()}
    cpu = {key: r.counters.get("cpu_s.total", 0.0) for key, r in recs.items()}
    order = [key for key in planned if key in wall]
    listing = [key for key in run["listing"] if key in wall]
    total = sum(wall.values())
    plan_ms, list_ms = makespan([wall[key] for key in order], k), makespan([wall[key] for key in listing], k)
    bound = max(max(wall.values(), default=0.0), total / k)
    est = dict(map(tuple, sched.get("head", [])))
    both = [key for key in order if key in est]
    rank = None
    if len(both) > 2:
        rank = round(float(spearmanr([est[key] for key in both], [wall[key] for key in both]).statistic), 3)
    return {"basis": sched.get("basis"), "planned_order": [[key, est.get(key)] for key in order],
            "unit_wall_s": {key: round(wall[key], 2) for key in order},
            "unit_cpu_s": {key: round(cpu[key], 2) for key in order},
            "estimate_vs_measured_spearman": rank,
            "planned_makespan_s": round(plan_ms, 2), "listing_makespan_s": round(list_ms, 2),
            "lower_bound_s": round(bound, 2),
            "model_efficiency_planned": round(total / (k * plan_ms), 3) if plan_ms else None,
            "model_efficiency_listing": round(total / (k * list_ms), 3) if list_ms else None,
            # The same from CPU seconds: on a shared machine a unit's wall time depends on the others' load.
            "model_efficiency_planned_cpu": _order_efficiency([cpu[key] for key in order], k),
            "model_efficiency_listing_cpu": _order_efficiency([cpu[key] for key in listing], k)}


def _order_efficiency(costs: list[float], k: int) -> float | None:
    span = makespan(costs, k)
    return round(sum(costs) / (k * span), 3) if span else None


def bench_scaling(inputs_root: Path, work: Path, over: dict, env: dict, ray: bool,
                  only: tuple[str, ...] = ()) -> dict:
    modes = [("local1", ["--workers", "1"], 1), ("local2", ["--workers", "2"], 2)]
    if ray:
        modes.append(("ray2", ["--executor", "ray", "--workers", "2"], 2))
    modes = [m for m in modes if not only or m[0] in only or m[0] == "local1"]  # local1 is the base
    out: dict = {"cores": os.cpu_count()}
    digests = {}
    for name, flags, k in modes:
        run = run_scenes(inputs_root, work, f"scaling-{name}", over, flags, env)
        recs = run["records"]
        images = _sum(recs, "images")
        unit_s = sum(r.duration_s for r in recs.values())
        stage_s = run["stage_s"] or run["wall_s"]
        out[name] = {"workers": k, "units": len(recs), "images": int(images), "stage_wall_s": round(stage_s, 2),
                     "process_wall_s": round(run["wall_s"], 2), "images_per_s": round(images / stage_s, 3),
                     "cpu_s_per_image": round(_sum(recs, "cpu_s.total") / images, 4) if images else None,
                     "overhead_s_per_unit": round((k * stage_s - unit_s) / max(len(recs), 1), 3),
                     "load_before": run["load_before"], "load_after": run["load_after"]}
        out[name]["makespan_model"] = makespan_model(run, 2)  # local1: its clean unit costs on 2 workers
        print(f"  scaling {name}: {json.dumps(out[name])}", file=sys.stderr, flush=True)
        digests[name] = run["digest"]
        shutil.rmtree(run["root"], ignore_errors=True)
    base = out["local1"]["images_per_s"]
    for name, _, k in modes:
        out[name]["efficiency"] = round(out[name]["images_per_s"] / (k * base), 3) if base else None
    out["same_digest"] = len(set(digests.values())) == 1
    out["digests"] = digests
    return out


def memory_unit(n_images: int) -> dict:
    """Scene overrides of the memory part: one scene of at least ``n_images`` 640×480 images
    (the domestic render), ≤ 3 objects with 5 grasps each, so that the images dominate."""
    return {"render": {"min_images": n_images, "max_rejections": 2}, "grasp_test": {"max_grasps_per_object": 5},
            "drop": {"max_objects": 3}}


def bench_memory(inputs_root: Path, work: Path, overrides_for: Callable[[int], dict], images: list[int],
                 env: dict) -> dict:
    """Peak RSS of one worker process per unit size: one unit of ``n`` images per run."""
    rows = []
    for n in images:
        run = run_scenes(inputs_root, work, f"memory-{n}", overrides_for(n), ["--workers", "1"], env)
        (rec,) = run["records"].values()
        rows.append({"images": int(rec.counters.get("images", 0)),
                     "peak_rss_mb": round(rec.counters.get("worker.peak_rss_mb", 0.0), 1),
                     "cpu_s": round(rec.counters.get("cpu_s.total", 0.0), 1),
                     "cpu_s_write": round(rec.counters.get("cpu_s.write", 0.0), 2), "digest": run["digest"]})
        print(f"  memory: {json.dumps(rows[-1])}", file=sys.stderr, flush=True)
        shutil.rmtree(run["root"], ignore_errors=True)
    x = np.array([r["images"] for r in rows], dtype=np.float64)
    y = np.array([r["peak_rss_mb"] for r in rows], dtype=np.float64)
    slope, intercept = np.polyfit(x, y, 1) if len(rows) > 1 else (0.0, float(y[0]))
    return {"units": rows, "mb_per_image": round(float(slope), 3), "mb_at_0_images": round(float(intercept), 1),
            "peak_rss_mb_max": float(y.max()), "images_max": int(x.max())}


def bench_leak(inputs_root: Path, work: Path, over: dict, env: dict) -> dict:
    run = run_scenes(inputs_root, work, "leak", over, ["--workers", "1"], env)
    recs = sorted(run["records"].values(), key=lambda r: r.key)
    rss = [r.counters.get("worker.rss_mb", 0.0) for r in recs]
    tenth = max(1, len(rss) // 10)
    first, last = sum(rss[:tenth]) / tenth, sum(rss[-tenth:]) / tenth
    shutil.rmtree(run["root"], ignore_errors=True)
    return {"scenes": len(rss), "rss_mb_first_tenth": round(first, 1), "rss_mb_last_tenth": round(last, 1),
            "change": round(last / first - 1.0, 3) if first else None, "rss_mb_min": round(min(rss), 1),
            "rss_mb_max": round(max(rss), 1), "rss_mb_every_10th": [round(x, 1) for x in rss[::10]],
            "cpu_s_per_scene": round(sum(r.counters.get("cpu_s.total", 0.0) for r in recs) / max(len(recs), 1), 3)}


@contextlib.contextmanager
def _patched(patches: Sequence[tuple[object, str, Callable]]) -> Iterator[None]:
    """Each (owner, attribute, replacement) set for the duration of the block, the originals
    put back afterwards (also when the block raises)."""
    saved = [(owner, name, getattr(owner, name)) for owner, name, _ in patches]
    try:
        for owner, name, value in patches:
            setattr(owner, name, value)
        yield
    finally:
        for owner, name, value in saved:
            setattr(owner, name, value)


def bench_floor(inputs_root: Path, work: Path, over: dict) -> dict:
    """The same scenes as ``cost``, run twice in this process with the engine calls timed.

    First pass, the floor: the CPU spent inside pybullet's ``stepSimulation`` during the grasp
    trials (``BoundCalls.step``) and inside the renderer's ``getCameraImage``
    (``PhysicsWorld.camera_image``, which adds ~0.3 ms per 640 × 480 image reshaping the
    buffers). With the labels and images unchanged, no change to our own code can bring those
    steps below these figures. Only these two calls are wrapped (~1 µs per call), and
    ``PhysicsWorld.step`` (the drop's settling and the trial worlds' settling before their
    trials: engine steps on whose results the object poses, and so the images and labels, depend), so
    the stage's own CPU counters of this pass compare with the floor in one process
    (``floor_ratio_in_process``, ``floor_with_settling_ratio_in_process``).

    Second pass: every pybullet call timed (``pybullet_all_cpu_s_per_image``, by function), the
    engine work our code asks for beyond the floor's two calls (contact queries, ray tests,
    loading, state restores, the drop's own steps). ``engine_ratio_in_process`` is that pass's
    stage CPU over it: an upper bound, since the wrappers (~2 µs per call) count as our code
    (dividing by the first pass's stage CPU instead would mix two passes, which the machine's
    speed drift between them can move by 0.2)."""
    import time as _time

    from homegrasp.cli.app import app
    from homegrasp.stages.sim.physics import BoundCalls, PhysicsWorld

    def run_stage(name: str) -> dict:
        root, cfg_path = _fresh_root(inputs_root, work, name, over)
        try:
            app(["run", "--preset", "domestic", "--config", str(cfg_path), "--split", "train", "--out", str(root),
                 "--stages", STAGE, "--workers", "1"], standalone_mode=False)
        except SystemExit as exc:  # exit 1: some scenes could not be built (counted by ``cost``)
            if exc.code not in (0, 1, None):
                raise
        recs = LocalStore(root).done_records(STAGE)
        shutil.rmtree(root, ignore_errors=True)
        return recs

    engine = {"step_s": 0.0, "steps": 0, "render_s": 0.0, "renders": 0, "settle_s": 0.0, "settle_steps": 0}

    def timed_into(fn, seconds: str, count: str, n=lambda *args, **kwargs: 1):
        """``fn`` with its CPU added to engine[seconds] and n(arguments) to engine[count]."""
        def call(*args, **kwargs):
            t0 = _time.process_time()
            try:
                return fn(*args, **kwargs)
            finally:
                engine[seconds] += _time.process_time() - t0
                engine[count] += n(*args, **kwargs)
        return call

    floor_calls = [
        # the grasp trials' per-step call (drops and settling use PhysicsWorld.step)
        (BoundCalls, "step", timed_into(BoundCalls.step, "step_s", "steps")),
        # getCameraImage and the reshape of its buffers
        (PhysicsWorld, "camera_image", timed_into(PhysicsWorld.camera_image, "render_s", "renders")),
        # the drop's settling and the trial worlds' settling, n steps a call
        (PhysicsWorld, "step", timed_into(PhysicsWorld.step, "settle_s", "settle_steps",
                                          lambda world, n=1: int(n))),
    ]
    with _patched(floor_calls):
        recs = run_stage("floor")

    # Every pybullet call: each call's CPU is counted once, by the outermost pybullet function.
    # The calls go through a world's BulletClient (its __getattr__ binds the client id) or
    # through the partials ``BoundCalls`` binds once per world; both are wrapped, the module is
    # not (the client binds the id only for builtins).
    import functools

    from pybullet_utils.bullet_client import BulletClient

    by_call: dict[str, float] = {}
    depth = [0]

    def timed(name, fn):
        def call(*args, **kwargs):
            if depth[0]:
                return fn(*args, **kwargs)
            depth[0] += 1
            t0 = _time.process_time()
            try:
                return fn(*args, **kwargs)
            finally:
                by_call[name] = by_call.get(name, 0.0) + _time.process_time() - t0
                depth[0] -= 1
        return call

    client_getattr = BulletClient.__getattr__
    bound_init = BoundCalls.__init__

    def timed_getattr(client, name):
        attr = client_getattr(client, name)
        return timed(name, attr) if callable(attr) else attr

    def timed_bound_init(calls, client_id):
        bound_init(calls, client_id)
        for slot in BoundCalls.__slots__:
            fn = getattr(calls, slot)
            if isinstance(fn, functools.partial):
                setattr(calls, slot, timed(fn.func.__name__, fn))

    with _patched([(BulletClient, "__getattr__", timed_getattr), (BoundCalls, "__init__", timed_bound_init)]):
        recs_all = run_stage("engine")
    images = _sum(recs, "images")
    images_all = _sum(recs_all, "images")
    if images != images_all or {k: r.digest for k, r in recs.items()} != {k: r.digest for k, r in recs_all.items()}:
        raise RuntimeError("the floor's two passes produced different units: the timing changed what was computed")
    per = lambda x: round(x / images, 4) if images else None  # noqa: E731
    return {"images": int(images), "cpu_s_per_image": per(_sum(recs, "cpu_s.total")),
            "cpu_s_per_image_all_calls_timed": per(_sum(recs_all, "cpu_s.total")),
            "physics_cpu_s_per_image": per(_sum(recs, "cpu_s.physics")),
            "engine_step_cpu_s_per_image": per(engine["step_s"]), "engine_steps": engine["steps"],
            "engine_step_ms": round(1000 * engine["step_s"] / engine["steps"], 4) if engine["steps"] else None,
            "render_cpu_s_per_image": per(_sum(recs, "cpu_s.render")),
            "engine_render_cpu_s_per_image": per(engine["render_s"]), "engine_renders": engine["renders"],
            "floor_cpu_s_per_image": per(engine["step_s"] + engine["render_s"]),
            # the drop's and the trial worlds' settling steps (fixed by the bytes as much as the trials')
            "engine_settle_cpu_s_per_image": per(engine["settle_s"]), "engine_settle_steps": engine["settle_steps"],
            "floor_with_settling_cpu_s_per_image": per(engine["step_s"] + engine["render_s"] + engine["settle_s"]),
            "pybullet_all_cpu_s_per_image": per(sum(by_call.values())),
            "pybullet_cpu_s_per_image_by_call": {k: per(v) for k, v in sorted(by_call.items(), key=lambda kv: -kv[1])
                                                 if v >= 0.001 * images}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", default="all",
                    help="all, or a comma-separated list of cost, floor, scaling, memory, leak (e.g. cost,floor: "
                         "both figures of the floor ratio in one run)")
    ap.add_argument("--scenes", type=int, default=8, help="train scenes of the cost part")
    ap.add_argument("--scaling-scenes", type=int, default=8, help="train scenes of each scaling run")
    ap.add_argument("--scaling-cheap", action="store_true",
                    help="scaling on the leak part's cheap scenes (160x120, few grasps): many small units")
    ap.add_argument("--memory-images", default="25,50,100,200", help="images per unit of the memory part's runs")
    ap.add_argument("--leak-scenes", type=int, default=200)
    ap.add_argument("--max-per-set", type=int, default=6, help="objects per built-in / OCRTOC set")
    ap.add_argument("--tables", type=int, default=6)
    ap.add_argument("--shelves", type=int, default=6)
    ap.add_argument("--workers", type=int, default=2, help="engine workers building the input stages")
    ap.add_argument("--no-ocrtoc", action="store_true", help="leave out the OCRTOC meshes of ../shared/data")
    ap.add_argument("--no-ray", action="store_true", help="scaling without the Ray executor")
    ap.add_argument("--scaling-modes", default="", help="scaling: only these of local2,ray2 (local1 always runs)")
    ap.add_argument("--data", type=Path, default=None,
                    help="keep the input stages' root in this directory (re-runs skip its committed units)")
    ap.add_argument("--out", type=Path, default=REPO / "bench" / "results" / "throughput.json")
    args = ap.parse_args()
    wanted = {p.strip() for p in args.part.split(",") if p.strip()}
    known = {"all", "cost", "floor", "scaling", "memory", "leak"}
    if not wanted or wanted - known:
        ap.error(f"--part: unknown {sorted(wanted - known)}; allowed: {sorted(known)}")
    if "all" in wanted:
        wanted = known
    tmp = Path(tempfile.mkdtemp(prefix="homegrasp_bench_throughput_"))
    result: dict = {"config": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
                    "cores": os.cpu_count()}
    env: dict[str, str] = {}
    try:
        data = args.data.resolve() if args.data is not None else tmp / "data"
        data.mkdir(parents=True, exist_ok=True)
        env = _env(tmp)
        inputs_root = data / "inputs"
        n_max = max(args.scenes, args.scaling_scenes, args.leak_scenes)
        base = overrides(data / "object_sets", args.max_per_set, not args.no_ocrtoc, n_max, args.tables, args.shelves)
        config = load_config("domestic", overrides=base)
        env["HOMEGRASP_CACHE"] = str(data / "cache")  # CoACD decompositions outlive the run with --data
        os.environ.update({k: env[k] for k in ("HOMEGRASP_CACHE", "OMP_NUM_THREADS")})
        result["inputs"] = build_dataset(inputs_root, config, workers=args.workers)
        result["object_sets"] = [Path(s).stem for s in config.objects.sets]
        print(f"  inputs: {result['inputs']}", file=sys.stderr, flush=True)
        work = tmp / "runs"
        work.mkdir()
        mk = lambda n, extra=None: overrides(data / "object_sets", args.max_per_set, not args.no_ocrtoc, n,  # noqa: E731
                                             args.tables, args.shelves, extra)
        if "cost" in wanted:
            result["cost"] = bench_cost(inputs_root, work, mk(args.scenes), env)
            print(f"  cost: {json.dumps(result['cost'])}", file=sys.stderr, flush=True)
        if "floor" in wanted:
            result["floor"] = bench_floor(inputs_root, work, mk(args.scenes))
            print(f"  floor: {json.dumps(result['floor'])}", file=sys.stderr, flush=True)
        if "scaling" in wanted:
            extra = LEAK_OVERRIDES if args.scaling_cheap else None
            result["scaling"] = bench_scaling(inputs_root, work, mk(args.scaling_scenes, extra), env, not args.no_ray,
                                              tuple(m for m in args.scaling_modes.split(",") if m))
            result["scaling"]["cheap_scenes"] = bool(args.scaling_cheap)
            print(f"  scaling: {json.dumps(result['scaling'])}", file=sys.stderr, flush=True)
        if "memory" in wanted:
            counts = [int(n) for n in args.memory_images.split(",") if n.strip()]
            result["memory"] = bench_memory(inputs_root, work, lambda n: mk(1, memory_unit(n)), counts, env)
        if "leak" in wanted:
            result["leak"] = bench_leak(inputs_root, work, mk(args.leak_scenes, LEAK_OVERRIDES), env)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        if env:
            shutil.rmtree(Path(env["RAY_AUTH_TOKEN_PATH"]).parent, ignore_errors=True)
    # (stage CPU per image) / (pybullet CPU per image) of the same run (issue 21 item 7)
    if "floor" in result and result["floor"]["floor_cpu_s_per_image"] and result["floor"]["cpu_s_per_image"]:
        # both figures from the floor part's process (the stage's counters of its first pass)
        f = result["floor"]
        f["floor_ratio_in_process"] = round(f["cpu_s_per_image"] / f["floor_cpu_s_per_image"], 3)
        f["floor_with_settling_ratio_in_process"] = round(f["cpu_s_per_image"]
                                                          / f["floor_with_settling_cpu_s_per_image"], 3)
        if f.get("pybullet_all_cpu_s_per_image"):
            f["engine_ratio_in_process"] = round(f["cpu_s_per_image_all_calls_timed"]
                                                 / f["pybullet_all_cpu_s_per_image"], 3)
    if "cost" in result and "floor" in result and result["floor"]["floor_cpu_s_per_image"]:
        result["floor_ratio"] = round(result["cost"]["cpu_s_per_image"] / result["floor"]["floor_cpu_s_per_image"], 3)
        # over all the engine's CPU (every pybullet call the stage makes, the drop's steps included)
        if result["floor"].get("pybullet_all_cpu_s_per_image"):
            result["engine_ratio"] = round(result["cost"]["cpu_s_per_image"]
                                           / result["floor"]["pybullet_all_cpu_s_per_image"], 3)
    text = json.dumps(result, indent=1, sort_keys=True)
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text + "\n")
    parts = []
    if "cost" in result:
        c = result["cost"]
        parts.append(f"{c['scenes']} domestic scenes, {c['images']} images: {c['cpu_s_per_image']} CPU-s/image "
                     f"({c['projected_core_hours_542055_images']} core-h for 542,055 images), "
                     f"{c['orientations_per_cpu_s']} orientations/CPU-s, {c['physics_trials']} trials at "
                     f"{c['physics_trial_mean_ms']} ms, {c['worlds_built']} worlds")
    if "floor" in result:
        f = result["floor"]
        parts.append(f"engine floor {f['floor_cpu_s_per_image']} CPU-s/image (stepSimulation "
                     f"{f['engine_step_cpu_s_per_image']}, getCameraImage {f['engine_render_cpu_s_per_image']})"
                     + (f"; stage / floor {result['floor_ratio']}" if "floor_ratio" in result else "")
                     + (f" (in the floor's process {f['floor_ratio_in_process']}; with the drop's and settling's "
                        f"steps {f['floor_with_settling_cpu_s_per_image']}: "
                        f"{f['floor_with_settling_ratio_in_process']})" if "floor_ratio_in_process" in f else "")
                     + (f"; stage / all pybullet CPU ({f['pybullet_all_cpu_s_per_image']}) {result['engine_ratio']}"
                        if "engine_ratio" in result else ""))
    if "scaling" in result:
        s = result["scaling"]
        parts.append("scaling " + ", ".join(f"{k} eff {v['efficiency']} ({v['overhead_s_per_unit']} s/unit overhead; "
                                            f"order model 2 workers (CPU-s): planned {v['makespan_model']['model_efficiency_planned_cpu']}"
                                            f" vs listing {v['makespan_model']['model_efficiency_listing_cpu']})"
                                            for k, v in s.items() if isinstance(v, dict) and "efficiency" in v)
                     + f", same digest {s['same_digest']}")
    if "memory" in result:
        m = result["memory"]
        parts.append("peak RSS per unit " + ", ".join(f"{r['images']} images {r['peak_rss_mb']} MB" for r in m["units"])
                     + f" ({m['mb_per_image']} MB per image)")
    if "leak" in result:
        m = result["leak"]
        parts.append(f"memory over {m['scenes']} scenes {m['rss_mb_first_tenth']} -> {m['rss_mb_last_tenth']} MB "
                     f"({100 * (m['change'] or 0):+.1f} %)")
    print(f"throughput ({os.cpu_count()} cores): " + "; ".join(parts))


if __name__ == "__main__":
    main()
