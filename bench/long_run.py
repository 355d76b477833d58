"""A real run at 10x today's (issue 21, item 9): a domestic-configuration run of at least
``--target-images`` labelled images on ``--workers`` local workers, interrupted by a SIGKILL
of the driver and by a SIGKILL of a pool worker, resumed to completion, then ``homegrasp
check`` and ``check --deep --sample 200``.

The workload is ``bench/throughput.py``'s (the domestic preset with its overrides,
``bench.throughput.overrides``): ``--preset domestic`` (SPEC defaults: 300 grasps per object,
12 orientations, 640x480 images, lambda_o / lambda_i from the furniture, the preset's drop,
render and noise settings), reduced only in its inputs: the built-in object sets
(procedural household, blocks, pybullet household) plus the OCRTOC meshes of
``../shared/data/objects/ocrtoc`` when present, ``--max-per-set`` objects each and no
``objects.select`` (the preset draws 20 per EGAD complexity level from 4 sets), ``--tables``
procedural tables and ``--shelves`` shelves (the preset: 50 + 50), and every scene in the
train split (``scenes.scenes_per_split`` {train: N, val: 0, test: 0}, one scene per unit).

Phases (each recorded in ``DATA/long_run_state.json``; a re-started script skips the
phases it finished and resumes the dataset root, whose committed units are skipped):

1. ``pilot``: every stage with ``--pilot-scenes`` scenes (objects, grasps, furniture and
   the first scenes). N, the scene count (``--scenes`` sets it): the fewest scenes whose
   expected images (max(lambda_i, min_images) of the furniture each scene draws, the
   stage's own first draw), scaled by the pilot's committed / expected images, reach
   ``--target-images`` x ``--margin``.
2. ``kill_driver``: the run with N scenes; ``--kill-delay-s`` after its ``--kill-driver-after``-th
   committed scene unit, SIGKILL of the driver; then whether its pool workers are gone (pid
   and parent pid of each, polled for ``--orphan-wait`` s). Units go largest first (a large
   shelf's unit is ~10x a table's) and a SIGKILL loses what is in flight, so each kill comes
   shortly after a unit starts.
3. ``kill_worker``: the same command resumes; ``--kill-delay-s`` after its
   ``--kill-worker-after``-th commit (default 0: after its start), SIGKILL of the pool worker
   that used the most CPU in the last seconds (a unit in flight: the attempts under
   ``scenes.simulate/.tmp`` at that moment are recorded); the run goes on.
4. ``resume``: the same command until the plan has nothing left to run (a unit that failed
   as ``rejected`` -- a scene that could not be built after its re-draws -- stays failed;
   any other failure is an error of the run); more scenes are added while the committed
   images are fewer than ``--target-images``.
5. ``check`` and ``check --deep --sample 200``: 0 violations each.

While a command runs, its process tree (driver, pool workers, the spawn resource tracker) is
sampled every ``--sample-s`` seconds with psutil: each process's CPU seconds (user + system,
last sample) and peak RSS. Figures (``report``): stage CPU-s per image (``cpu_s.total`` of
the committed units' done records) and all CPU-s per image (every sampled process of every
command, work lost to the kills included), disk bytes per image (``du`` of the root and of
the ``scenes.simulate`` group), peak RSS per worker (sampled, and the done records'
``worker.peak_rss_mb``), units failed with their reasons (failure records), the scene
re-draw rate (``scenes.redraws`` / scenes drawn), the projection for 542,055 images in
core-hours and terabytes, and the run log's summary (``_homegrasp/logs``: one line per run).

Prints JSON and one summary line; writes JSON to ``--out`` (default
``bench/results/long_run.json``). The dataset stays in ``--data`` (default under the system
temp dir), never in the repository.

    OMP_NUM_THREADS=1 .venv/bin/python bench/long_run.py [--data DIR] [--target-images 5000]
        [--scenes N] [--pilot-scenes 4] [--workers 2] [--max-per-set 6] [--tables 6] [--shelves 6]
        [--no-ocrtoc] [--deep-sample 200] [--report-only]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import psutil
import yaml

REPO = Path(__file__).resolve().parents[1]
sys.path.append(str(REPO))  # for ``bench.*``; ``homegrasp`` comes from the installed package (or PYTHONPATH)

from bench.throughput import THESIS_IMAGES, overrides  # noqa: E402
from homegrasp.pipeline.store import LocalStore  # noqa: E402

STAGE = "scenes.simulate"
STATE = "long_run_state.json"


# ---------------------------------------------------------------- the process tree, sampled
def _role(proc: psutil.Process, driver_pid: int) -> str:
    if proc.pid == driver_pid:
        return "driver"
    try:
        cmd = " ".join(proc.cmdline())
    except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
        return "unknown"
    if "resource_tracker" in cmd:
        return "resource_tracker"
    if "spawn_main" in cmd or "multiprocessing" in cmd:
        return "worker"
    return "other"


class TreeSampler:
    """Samples a driver's process tree every ``period`` seconds (a daemon thread): per pid
    its role, CPU seconds (user + system, the last sample), peak RSS (MiB), first and last
    seen (seconds since the sampler started)."""

    def __init__(self, driver_pid: int, period: float):
        self.driver_pid = driver_pid
        self.period = period
        self.procs: dict[int, dict] = {}
        self._handles: dict[int, psutil.Process] = {}
        self._stop = threading.Event()
        self._t0 = time.perf_counter()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while not self._stop.is_set():
            self.sample()
            self._stop.wait(self.period)

    def sample(self) -> None:
        try:
            root = self._handles.setdefault(self.driver_pid, psutil.Process(self.driver_pid))
            tree = [root, *root.children(recursive=True)]
        except (psutil.NoSuchProcess, psutil.ZombieProcess):
            tree = list(self._handles.values())
        now = round(time.perf_counter() - self._t0, 1)
        with self._lock:
            for p in tree:
                h = self._handles.setdefault(p.pid, p)
                try:
                    with h.oneshot():
                        cpu = h.cpu_times()
                        rss = h.memory_info().rss / 2**20
                except (psutil.NoSuchProcess, psutil.ZombieProcess, psutil.AccessDenied):
                    continue
                rec = self.procs.setdefault(h.pid, {"role": _role(h, self.driver_pid), "cpu_s": 0.0,
                                                    "peak_rss_mb": 0.0, "first_s": now, "cpu_hist": []})
                rec["cpu_s"] = max(rec["cpu_s"], cpu.user + cpu.system)
                rec["peak_rss_mb"] = max(rec["peak_rss_mb"], rss)
                rec["last_s"] = now
                rec["cpu_hist"] = [*rec["cpu_hist"][-9:], (now, rec["cpu_s"])]

    def busiest_worker(self, window_s: float = 5.0) -> int | None:
        """The live pool worker with the most CPU seconds in the last ``window_s`` seconds."""
        best, best_cpu = None, 0.0
        with self._lock:
            for pid, rec in self.procs.items():
                if rec["role"] != "worker" or not psutil.pid_exists(pid):
                    continue
                hist = rec["cpu_hist"]
                recent = [c for t, c in hist if t >= hist[-1][0] - window_s]
                used = hist[-1][1] - recent[0] if recent else 0.0
                if used > best_cpu:
                    best, best_cpu = pid, used
        return best

    def workers(self) -> list[int]:
        with self._lock:
            return [pid for pid, rec in self.procs.items() if rec["role"] != "driver"]

    def stop(self) -> dict[int, dict]:
        self._stop.set()
        self._thread.join()
        self.sample()
        return {pid: {k: (round(v, 2) if isinstance(v, float) else v) for k, v in rec.items() if k != "cpu_hist"}
                for pid, rec in self.procs.items()}


# ---------------------------------------------------------------- one command of the run
def _committed(root: Path) -> int:
    d = root / "_homegrasp" / "done" / STAGE
    try:
        return sum(1 for e in os.scandir(d) if e.name.endswith(".json"))
    except FileNotFoundError:
        return 0


def _in_flight(root: Path) -> list[str]:
    d = root / STAGE / ".tmp"
    try:
        return sorted(e.name for e in os.scandir(d))
    except FileNotFoundError:
        return []


def _alive(pid: int) -> bool:
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


class _Adopted:
    """A driver this script did not start (``--adopt PID``: a run it watched before it was
    restarted), with the ``Popen`` calls ``run_command`` uses; its exit status is unknown."""

    def __init__(self, pid: int):
        self.pid = pid
        self.returncode: int | None = None
        self._p = psutil.Process(pid)

    def poll(self) -> int | None:
        if self.returncode is None and not _alive(self.pid):
            self.returncode = -9 if self._killed else 0
        return self.returncode

    _killed = False

    def wait(self) -> int | None:
        try:
            self._p.wait(timeout=60)
        except psutil.TimeoutExpired:
            pass
        return self.poll()


def run_command(cmd: list[str], env: dict, cwd: Path, log: Path, root: Path, period: float,
                kill: str | None = None, kill_after: int = 1, kill_delay_s: float = 30.0,
                orphan_wait: float = 30.0, adopt: int | None = None) -> dict:
    """Run ``cmd`` (a ``homegrasp run``; or watch the running driver ``adopt``), sampling its
    tree; ``kill`` = "driver" or "worker": SIGKILL that ``kill_delay_s`` seconds after the
    ``kill_after``-th scene unit this command commits (units are dispatched largest first and
    a SIGKILL loses the units in flight, so it comes soon after a commit: the new unit in
    flight has run ``kill_delay_s``). Returns what happened."""
    c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    with log.open("a") as fh:
        fh.write(f"\n### {time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())} {' '.join(cmd)} (kill={kill}"
                 + (f", adopted driver {adopt}" if adopt else "") + ")\n")
        fh.flush()
        proc = _Adopted(adopt) if adopt else subprocess.Popen(cmd, cwd=cwd, env=env, stdout=fh,
                                                              stderr=subprocess.STDOUT)
        sampler = TreeSampler(proc.pid, period)
        event: dict | None = None
        committed_start = _committed(root)
        armed_at: float | None = None
        while proc.poll() is None:
            time.sleep(period)
            if kill is None or event is not None:
                continue
            if armed_at is None:
                if _committed(root) - committed_start >= kill_after:
                    armed_at = time.perf_counter()
                continue
            if time.perf_counter() - armed_at < kill_delay_s:
                continue
            if kill == "driver":
                sampler.sample()
                children = sampler.workers()
                flight = _in_flight(root)
                os.kill(proc.pid, signal.SIGKILL)
                if isinstance(proc, _Adopted):
                    proc._killed = True
                proc.wait()
                t_kill = time.perf_counter()
                gone: dict[int, float | None] = dict.fromkeys(children)
                while any(v is None for v in gone.values()) and time.perf_counter() - t_kill < orphan_wait:
                    for pid in gone:
                        if gone[pid] is None and not _alive(pid):
                            gone[pid] = round(time.perf_counter() - t_kill, 2)
                    time.sleep(0.1)
                left = []
                for pid, t in gone.items():
                    if t is None:
                        try:
                            p = psutil.Process(pid)
                            left.append({"pid": pid, "ppid": p.ppid(), "rss_mb": round(p.memory_info().rss / 2**20, 1)})
                        except psutil.NoSuchProcess:
                            pass
                event = {"killed": "driver", "pid": proc.pid, "committed": _committed(root), "in_flight": flight,
                         "children": {str(p): sampler.procs.get(p, {}).get("role") for p in children},
                         "children_gone_after_s": {str(p): t for p, t in gone.items()}, "orphans": left}
                for o in left:  # an orphan is a finding, not something to leave running
                    os.kill(o["pid"], signal.SIGKILL)
            elif kill == "worker":
                sampler.sample()
                pid = sampler.busiest_worker()
                if pid is None:
                    continue
                flight = _in_flight(root)
                os.kill(pid, signal.SIGKILL)
                event = {"killed": "worker", "pid": pid, "committed": _committed(root), "in_flight": flight,
                         "worker_cpu_s": round(sampler.procs[pid]["cpu_s"], 1)}
            with log.open("a") as fh2:
                fh2.write(f"### killed: {json.dumps(event)}\n")
        procs = sampler.stop()
    c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return {"cmd": cmd[3:], "rc": proc.returncode, "wall_s": round(time.perf_counter() - t0, 1),
            "rusage_children_cpu_s": round(c1.ru_utime + c1.ru_stime - c0.ru_utime - c0.ru_stime, 1),
            "sampled_cpu_s": round(sum(p["cpu_s"] for p in procs.values()), 1),
            "committed_before": committed_start, "committed_after": _committed(root),
            "kill": event, "processes": {str(k): v for k, v in procs.items()}, "adopted": adopt,
            "load_after": [round(x, 2) for x in os.getloadavg()]}


# ---------------------------------------------------------------- the root: plan, records
def config_for(data: Path, args: argparse.Namespace, scenes: int) -> dict:
    return overrides(data / "object_sets", args.max_per_set, not args.no_ocrtoc, scenes, args.tables, args.shelves)


def remaining(data: Path, args: argparse.Namespace, scenes: int) -> dict:
    """What a run with ``scenes`` scenes would still do: units to run / redo per stage, and
    the failed units it would retry (stage/key -> kind and first line of the message)."""
    from homegrasp.pipeline.engine import plan_run
    from homegrasp.registry import REGISTRY
    from homegrasp.schemas.config import load_config

    cfg = load_config("domestic", overrides={**config_for(data, args, scenes), "run": {"split": "train"}})
    todo: dict[str, int] = {}
    retry: dict[str, str] = {}
    store = LocalStore(data / "root")
    for st in plan_run(cfg, data / "root", REGISTRY):
        n = st.count("run") + st.count("redo")
        if n:
            todo[st.name] = n
        fails = store.failures(st.name)
        for u in st.units:
            if u.action == "retry":
                f = fails[u.key]
                retry[f"{st.name}/{u.key}"] = f.kind
    return {"todo": todo, "retry": retry}


def expected_images(data: Path, args: argparse.Namespace, scenes: int) -> list[float]:
    """The expected images of each of the first ``scenes`` scenes: max(lambda_i, render.min_images)
    of the furniture each scene draws (its generator's first draw, ``scene_simulation.unit_draws``,
    exactly as the stage makes it, on the committed furniture)."""
    from homegrasp.pipeline.testing import committed_inputs
    from homegrasp.registry import REGISTRY
    from homegrasp.schemas.config import load_config
    from homegrasp.stages.scenes.scene_simulation import unit_draws

    cfg = load_config("domestic", overrides={**config_for(data, args, scenes), "run": {"split": "train"}})
    inputs = committed_inputs(data / "root", cfg, STAGE, registry=REGISTRY)
    out = []
    for i in range(scenes):
        draws = unit_draws(cfg, f"train-{i:05d}", inputs)
        out.append(sum(max(ann.lambda_i, cfg.scenes.render.min_images) for ann, _ in draws))
    return out


def choose_scenes(data: Path, args: argparse.Namespace) -> dict:
    """The scene count: the fewest scenes whose expected images (``expected_images``), scaled by
    the pilot's committed / expected images, reach ``--target-images`` x ``--margin``.
    Images per scene vary ~5x between a small table and a large shelf, so the pilot's mean alone
    is no estimate (its 4 scenes: 55 per scene, the first 300 scenes' expectation: 92)."""
    c = scene_counters(data / "root")
    pilot_expected = sum(expected_images(data, args, args.pilot_scenes))
    ratio = c.get("images", 0) / pilot_expected if pilot_expected else 1.0
    out = {"pilot_images": c.get("images", 0), "pilot_expected_images": round(pilot_expected, 1),
           "pilot_ratio": round(ratio, 3)}
    if args.scenes:
        return {**out, "scenes": args.scenes}
    expected = expected_images(data, args, 20 * max(1, math.ceil(args.target_images / 100)))
    total = 0.0
    for n, e in enumerate(expected, 1):
        total += e * ratio
        if total >= args.target_images * args.margin:
            return {**out, "scenes": n, "expected_images": round(total)}
    raise RuntimeError(f"{len(expected)} scenes are expected to give {total:.0f} images, short of the target")


def scene_counters(root: Path) -> dict:
    recs = LocalStore(root).done_records(STAGE)
    tot: dict[str, float] = {}
    for r in recs.values():
        for k in ("images", "scenes", "scenes.redraws", "cpu_s.total"):
            tot[k] = tot.get(k, 0.0) + float(r.counters.get(k, 0.0))
    return {"units": len(recs), **{k: round(v, 2) for k, v in tot.items()}}


def _du(path: Path) -> int:
    out = subprocess.run(["du", "-sb", str(path)], capture_output=True, text=True, check=True).stdout
    return int(out.split()[0])


def _homegrasp(*args: str) -> list[str]:
    return [sys.executable, "-m", "homegrasp.cli", *args]


def timed_check(cmd: list[str], env: dict, cwd: Path, log: Path) -> dict:
    c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
    c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    with log.open("a") as fh:
        fh.write(f"\n### {' '.join(cmd)} -> {proc.returncode}\n{proc.stdout}{proc.stderr}")
    tail = [ln for ln in proc.stdout.splitlines() if ln.strip()][-6:]
    return {"cmd": cmd[3:], "rc": proc.returncode, "wall_s": round(time.perf_counter() - t0, 1),
            "cpu_s": round(c1.ru_utime + c1.ru_stime - c0.ru_utime - c0.ru_stime, 1), "tail": tail}


# ---------------------------------------------------------------- the phases
class Run:
    """The dataset root under ``data`` and the script's state file beside it."""

    def __init__(self, args: argparse.Namespace):
        self.args = args
        self.data = args.data.resolve()
        self.data.mkdir(parents=True, exist_ok=True)
        self.root = self.data / "root"
        self.log = self.data / "long_run.log"
        self.state_path = self.data / STATE
        self.state: dict = json.loads(self.state_path.read_text()) if self.state_path.exists() else {"phases": []}
        self.env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
                        HOMEGRASP_CACHE=str(self.data / "cache"))

    def save(self) -> None:
        tmp = self.state_path.with_suffix(".tmp")
        tmp.write_text(json.dumps(self.state, indent=1))
        os.replace(tmp, self.state_path)

    def done(self, name: str) -> bool:
        return any(p["phase"] == name for p in self.state["phases"])

    def run_cmd(self, scenes: int) -> list[str]:
        cfg = self.data / f"config-{scenes}.yaml"
        cfg.write_text(yaml.safe_dump(config_for(self.data, self.args, scenes)))
        return _homegrasp("run", "--preset", "domestic", "--config", str(cfg), "--split", "train",
                          "--workers", str(self.args.workers), "--out", str(self.root))

    def phase(self, name: str, scenes: int, kill: str | None = None, kill_after: int = 1) -> dict:
        t = time.strftime("%H:%M:%S", time.gmtime())
        adopt, self.args.adopt = self.args.adopt, None  # only the first command of this start
        print(f"  [{t}] {name}: {scenes} scenes, {_committed(self.root)} scene units committed"
              + (f", SIGKILL {kill} {self.args.kill_delay_s} s after its commit {kill_after}" if kill else "")
              + (f", adopted driver {adopt}" if adopt else ""), file=sys.stderr, flush=True)
        res = run_command(self.run_cmd(scenes), self.env, self.data, self.log, self.root, self.args.sample_s,
                          kill=kill, kill_after=kill_after, kill_delay_s=self.args.kill_delay_s,
                          orphan_wait=self.args.orphan_wait, adopt=adopt)
        res.update(phase=name, scenes=scenes, utc_end=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
        if res["kill"] is None and res["rc"] not in (0, 1):  # 1: some units failed (their records say why)
            raise RuntimeError(f"{name}: {' '.join(res['cmd'])} exited {res['rc']}; see {self.log}")
        self.state["phases"].append(res)
        self.save()
        print(f"  {name}: rc {res['rc']}, {res['wall_s']} s, sampled CPU {res['sampled_cpu_s']} s, "
              f"committed {res['committed_before']} -> {res['committed_after']}"
              + (f", kill {json.dumps(res['kill'])}" if res["kill"] else ""), file=sys.stderr, flush=True)
        return res

    def execute(self) -> None:
        a = self.args
        if not self.done("pilot"):
            self.phase("pilot", a.pilot_scenes)
        if "scenes" not in self.state:
            self.state.update(choose_scenes(self.data, a))
            self.save()
        n = int(self.state["scenes"])
        if not self.done("kill_driver"):
            self.phase("kill_driver", n, "driver", a.kill_driver_after)
        if not self.done("kill_worker"):
            self.phase("kill_worker", n, "worker", a.kill_worker_after)
        for _ in range(a.max_resumes):
            left = remaining(self.data, a, n)
            images = scene_counters(self.root).get("images", 0)
            errors = {k: v for k, v in left["retry"].items() if v != "rejected"}
            if not left["todo"] and not errors and images >= a.target_images:
                break
            if not left["todo"] and not errors:  # complete but short of images: more scenes
                per_scene = images / max(1, n)
                n += math.ceil((a.target_images - images) * a.margin / max(per_scene, 1.0))
                self.state["scenes"] = n
                self.save()
            self.phase("resume", n)
        self.state["complete"] = remaining(self.data, a, n)
        self.save()
        for name, extra in (("check", []), ("check_deep", ["--deep", "--sample", str(a.deep_sample)])):
            if name not in self.state:
                print(f"  [{time.strftime('%H:%M:%S', time.gmtime())}] {name}", file=sys.stderr, flush=True)
                self.state[name] = timed_check(_homegrasp("check", str(self.root), *extra), self.env, self.data,
                                               self.log)
                self.save()


# ---------------------------------------------------------------- the figures
def log_summary(root: Path) -> list[dict]:
    """One entry per run of the root's own log (``_homegrasp/logs/*.jsonl``): start time, the
    stages it ran (units ran / failed / seconds), lock take-overs, units crashed or retried,
    and whether it ended (a killed driver writes no ``run_end``)."""
    out = []
    for path in sorted((root / "_homegrasp" / "logs").glob("*.jsonl")):
        run: dict = {"log": path.name, "stages": {}, "units": 0, "unit_status": {}, "ended": False}
        for line in path.read_text().splitlines():
            try:
                ev = json.loads(line)
            except json.JSONDecodeError:  # a line cut by the SIGKILL
                run["cut_line"] = True
                continue
            kind = ev.get("event")
            if kind == "run_start":
                run["start_utc"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(ev["t"]))
            elif kind == "lock_takeover":
                run["lock_takeover_from_pid"] = ev.get("previous", {}).get("pid")
            elif kind == "unit":
                run["units"] += 1
                run["unit_status"][ev["status"]] = run["unit_status"].get(ev["status"], 0) + 1
                if (ev.get("attempts") or 1) > 1:
                    run.setdefault("retried", []).append(f"{ev['stage']}/{ev['key']} x{ev['attempts']}")
            elif kind == "stage_end":
                run["stages"][ev["stage"]] = {"ran": ev["ran"], "failed": ev["failed"], "seconds": ev["seconds"]}
            elif kind == "run_end":
                run.update(ended=True, ran=ev["ran"], failed=ev["failed"], seconds=ev["seconds"])
        out.append(run)
    return out


def report(r: Run) -> dict:
    st, root = r.state, r.root
    store = LocalStore(root)
    c = scene_counters(root)
    images, scenes = c.get("images", 0), c.get("scenes", 0)
    phases = st["phases"]
    all_cpu = sum(p["sampled_cpu_s"] for p in phases)
    pilot = next((p for p in phases if p["phase"] == "pilot"), None)
    recs = store.done_records(STAGE)
    pilot_scene_cpu = sum(float(rec.counters.get("cpu_s.total", 0.0)) for rec in recs.values()
                          if rec.key in {f"train-{i:05d}" for i in range(r.args.pilot_scenes)})
    workers: dict[str, float] = {}
    for p in phases:
        for pid, proc in p["processes"].items():
            if proc["role"] == "worker":
                workers[pid] = max(workers.get(pid, 0.0), proc["peak_rss_mb"])
    rec_rss: dict[int, float] = {}
    for rec in recs.values():
        rec_rss[rec.pid] = max(rec_rss.get(rec.pid, 0.0), float(rec.counters.get("worker.peak_rss_mb", 0.0)))
    failures = {}
    for stage in store.stages_with_records():
        for key, f in store.failures(stage).items():
            failures[f"{stage}/{key}"] = {"kind": f.kind, "exception": f.exception_type,
                                          "message": (f.message or "").splitlines()[0][:300]}
    failed_scenes = sum(1 for k, f in failures.items() if k.startswith(f"{STAGE}/") and f["kind"] == "rejected")
    redraws = c.get("scenes.redraws", 0)
    drawn = scenes + failed_scenes
    from homegrasp.schemas.config.scenes import DEFAULT_DROP_REDRAWS
    disk_root, disk_scenes = _du(root), _du(root / STAGE)
    stage_cpu = c.get("cpu_s.total", 0.0)
    per_image = stage_cpu / images if images else None
    all_per_image = all_cpu / images if images else None
    worker_rss = sorted(workers.values())
    out = {
        "data": str(r.data), "scenes_configured": st.get("scenes"),
        "pilot": {k: st.get(k) for k in ("pilot_images", "pilot_expected_images", "pilot_ratio", "expected_images")},
        "scene_units_committed": c.get("units"), "scenes": int(scenes), "images": int(images),
        "target_images": r.args.target_images, "complete": st.get("complete"),
        "stage_cpu_s": round(stage_cpu, 1), "stage_cpu_s_per_image": round(per_image, 4) if per_image else None,
        "all_cpu_s": round(all_cpu, 1), "all_cpu_s_per_image": round(all_per_image, 4) if all_per_image else None,
        "upstream_cpu_s": round(pilot["sampled_cpu_s"] - pilot_scene_cpu, 1) if pilot else None,
        "disk_bytes_root": disk_root, "disk_bytes_scenes": disk_scenes,
        "disk_bytes_per_image": round(disk_scenes / images) if images else None,
        "disk_bytes_per_image_root": round(disk_root / images) if images else None,
        "peak_rss_mb_per_worker_sampled": {k: round(v, 1) for k, v in sorted(workers.items())},
        "peak_rss_mb_worker_max": round(worker_rss[-1], 1) if worker_rss else None,
        "peak_rss_mb_worker_median": round(worker_rss[len(worker_rss) // 2], 1) if worker_rss else None,
        "peak_rss_mb_per_worker_records": {str(k): round(v, 1) for k, v in sorted(rec_rss.items())},
        "units_failed": failures,
        "redraws": int(redraws), "scenes_drawn": int(drawn), "scenes_failed_after_redraws": failed_scenes,
        "scenes_redrawn": sum(1 for rec in recs.values() if rec.counters.get("scenes.redraws", 0) > 0),
        "redraw_rate": round(redraws / drawn, 4) if drawn else None,
        "redraws_per_scene_incl_failed": round((redraws + DEFAULT_DROP_REDRAWS * failed_scenes) / drawn, 4)
        if drawn else None,
        "projection_542055": {
            "core_hours_stage": round(per_image * THESIS_IMAGES / 3600, 1) if per_image else None,
            "core_hours_all": round(all_per_image * THESIS_IMAGES / 3600, 1) if all_per_image else None,
            "terabytes": round(disk_scenes / images * THESIS_IMAGES / 1e12, 3) if images else None,
        },
        "kills": [p["kill"] for p in phases if p["kill"]],
        "phases": [{k: v for k, v in p.items() if k != "processes"} for p in phases],
        "check": st.get("check"), "check_deep": st.get("check_deep"),
        "status": subprocess.run(_homegrasp("status", str(root)), cwd=r.data, env=r.env, capture_output=True,
                                 text=True).stdout.splitlines(),
        "run_log": log_summary(root),
    }
    return out


def summary_line(res: dict) -> str:
    kills = "; ".join(
        f"SIGKILL {k['killed']} at {k['committed']} units ({len(k['in_flight'])} in flight"
        + (f", orphans {len(k['orphans'])}, children gone after {sorted(k['children_gone_after_s'].values(), key=str)} s"
           if k["killed"] == "driver" else "") + ")" for k in res["kills"])
    chk = res.get("check") or {}
    deep = res.get("check_deep") or {}
    p = res["projection_542055"]
    return (f"long run: {res['images']} images in {res['scenes']} scenes ({res['scene_units_committed']} units, "
            f"{res['scenes_failed_after_redraws']} failed after re-draws, re-draw rate {res['redraw_rate']}); "
            f"{res['stage_cpu_s_per_image']} stage CPU-s/image, {res['all_cpu_s_per_image']} all CPU-s/image; "
            f"{res['disk_bytes_per_image']} B/image; worker peak RSS max {res['peak_rss_mb_worker_max']} MB; {kills}; "
            f"check rc {chk.get('rc')}, deep rc {deep.get('rc')}; 542,055 images: {p['core_hours_stage']} core-h "
            f"(stage) / {p['core_hours_all']} (all), {p['terabytes']} TB")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path(tempfile.gettempdir()) / "homegrasp_long_run",
                    help="the dataset root, cache and state (outside the repository); re-running resumes")
    ap.add_argument("--target-images", type=int, default=5000)
    ap.add_argument("--scenes", type=int, default=0, help="scene count (default: from the pilot's images per scene)")
    ap.add_argument("--pilot-scenes", type=int, default=4)
    ap.add_argument("--margin", type=float, default=1.1, help="scenes for target x margin images (pilot estimate)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--max-per-set", type=int, default=6, help="objects per built-in / OCRTOC set")
    ap.add_argument("--tables", type=int, default=6)
    ap.add_argument("--shelves", type=int, default=6)
    ap.add_argument("--no-ocrtoc", action="store_true", help="leave out the OCRTOC meshes of ../shared/data")
    ap.add_argument("--kill-driver-after", type=int, default=2, help="SIGKILL the driver after its n-th commit")
    ap.add_argument("--kill-worker-after", type=int, default=0, help="SIGKILL a worker after the n-th commit")
    ap.add_argument("--kill-delay-s", type=float, default=30.0, help="seconds after that commit")
    ap.add_argument("--adopt", type=int, default=None,
                    help="watch this running driver (of the phase this start resumes) instead of starting one")
    ap.add_argument("--orphan-wait", type=float, default=30.0, help="seconds to wait for the workers to exit")
    ap.add_argument("--max-resumes", type=int, default=4)
    ap.add_argument("--deep-sample", type=int, default=200)
    ap.add_argument("--sample-s", type=float, default=1.0, help="process-tree sampling period (s)")
    ap.add_argument("--report-only", action="store_true", help="only the figures of what the state file holds")
    ap.add_argument("--out", type=Path, default=REPO / "bench" / "results" / "long_run.json")
    args = ap.parse_args()
    r = Run(args)
    if not args.report_only:
        r.execute()
    res = report(r)
    text = json.dumps(res, indent=1, sort_keys=True)
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text + "\n")
    print(summary_line(res))


if __name__ == "__main__":
    main()
