"""The driver at many units (issue 21, item 5): a synthetic plugin stage of trivial units
(``tests/scale_stages.py``: one small JSON file per unit), so only the engine is measured.

For each unit count of ``--units`` (default 1000,10000; the issue's figures are 1,000 vs
100,000): ``homegrasp run`` with ``--workers`` pool workers: the driver's peak RSS (polled
as ``VmHWM`` of the driver process alone), the dispatch rate (units / stage seconds of the
run log), the CPU seconds per unit of driver and workers together (the run's children
rusage: on a shared machine the wall rate depends on the others' load, CPU does not) and
the rate that CPU cost allows on the machine's cores. Then on the committed root the wall
and CPU seconds of a no-op re-run, ``run --dry-run``, ``status --stage-plugin``, ``digest
--stage-plugin`` and ``check --stage-plugin``. ``--s3-units N`` does the same on a bucket
of a local S3 server process (moto, as in the tests) at N units, with each command's HTTP
requests counted in the server's log. Prints JSON (also to
``--out``) and one summary line, with the load average before and after each run.

    OMP_NUM_THREADS=1 .venv/bin/python bench/engine_scale.py [--units 1000,10000] [--workers 2]
        [--s3-units 10000] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.append(str(REPO))  # ``homegrasp`` comes from the installed package (or PYTHONPATH)

from homegrasp.pipeline.store import open_store  # noqa: E402
from homegrasp.pipeline.testing import LocalS3Server  # noqa: E402

PLUGIN = REPO / "tests" / "scale_stages.py"
STAGE = "scale.trivial"


def _vm_hwm_mb(pid: int) -> float | None:
    """Peak resident set size of process ``pid`` alone (Linux ``VmHWM``), MiB."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def _command(*args: str) -> list[str]:
    return [sys.executable, "-m", "homegrasp.cli", *args]


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _timed(env: dict, cmd: list[str], ok: tuple[int, ...] = (0,)) -> dict:
    """Run ``cmd``: wall seconds, CPU seconds of it and its children, its peak RSS (MiB), stdout."""
    c0, t0 = _children_cpu(), time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    peak = None
    while proc.poll() is None:
        peak = _vm_hwm_mb(proc.pid) or peak
        time.sleep(0.05)
    out, err = proc.communicate()
    wall, cpu = time.perf_counter() - t0, _children_cpu() - c0
    if proc.returncode not in ok:
        raise RuntimeError(f"{' '.join(cmd)} exited {proc.returncode}:\n{out[-2000:]}\n{err[-2000:]}")
    return {"wall_s": round(wall, 2), "cpu_s": round(cpu, 2), "peak_rss_mb": round(peak, 1) if peak else None,
            "stdout": out}


def _stage_seconds(root: str) -> float | None:
    store = open_store(root)
    for name in store.list_names("_homegrasp/logs", ".jsonl"):
        text = store.read_text(f"_homegrasp/logs/{name}.jsonl") or ""
        for line in text.splitlines():
            ev = json.loads(line)
            if ev.get("event") == "stage_end" and ev.get("stage") == STAGE and ev.get("ran"):
                return float(ev["seconds"])
    return None


def _requests(log: Path | None) -> int | None:
    """The HTTP requests the S3 server has logged so far (one werkzeug line each), None without a server."""
    if log is None or not log.is_file():
        return None
    with log.open("rb") as f:
        return sum(1 for line in f if any(m in line for m in (b'"GET ', b'"PUT ', b'"POST ', b'"HEAD ', b'"DELETE ')))


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def measure(root: str, units: int, workers: int, env: dict, log: Path | None = None) -> dict:
    """One unit count on one root; with the S3 server's ``log``, each command's requests too."""
    env = dict(env, HOMEGRASP_SCALE_UNITS=str(units))
    run = ["run", "--preset", "tiny", "--out", root, "--stages", STAGE, "--stage-plugin", str(PLUGIN),
           "--workers", str(workers)]
    load0 = _load()
    r0 = _requests(log)
    first = _timed(env, _command(*run))
    r1 = _requests(log)
    stage_s = _stage_seconds(root)
    cpu_per_unit = first["cpu_s"] / units
    out = {"root": "s3" if "://" in root else "local", "units": units, "workers": workers, "run_s": first["wall_s"],
           "driver_peak_rss_mb": first["peak_rss_mb"], "stage_s": round(stage_s, 2) if stage_s else None,
           "units_per_s": round(units / stage_s, 1) if stage_s else None,
           "cpu_ms_per_unit": round(1000 * cpu_per_unit, 3),
           "units_per_s_on_idle_cores": round((os.cpu_count() or 1) / cpu_per_unit, 1)}
    if r0 is not None and r1 is not None:
        out["run_requests"] = r1 - r0
    for name, args in (("noop_rerun", run), ("dry_run", [*run, "--dry-run"]),
                       ("status", ["status", root, "--stage-plugin", str(PLUGIN)]),
                       ("digest", ["digest", root, "--stage-plugin", str(PLUGIN)]),
                       ("check", ["check", root, "--stage-plugin", str(PLUGIN)])):
        r0 = _requests(log)
        res = _timed(env, _command(*args))
        r1 = _requests(log)
        out[f"{name}_s"], out[f"{name}_cpu_s"] = res["wall_s"], res["cpu_s"]
        if r0 is not None and r1 is not None:
            out[f"{name}_requests"] = r1 - r0
        if name == "check":
            assert f"checked {units} units" in res["stdout"] and ": 0 violations" in res["stdout"], res["stdout"]
    out["load_before"], out["load_after"] = load0, _load()
    return out


def marginal(a: dict, b: dict) -> dict:
    """Per added unit between two runs (the fixed start-up of each command cancels): CPU-ms of
    the run and of each command, the driver's MB, and each command's CPU-s linearly
    extrapolated to 100,000 units (and 10,000 for a bucket)."""
    dn = b["units"] - a["units"]
    out: dict = {"units": [a["units"], b["units"]],
                 "run_cpu_ms_per_unit": round(1000 * (b["cpu_ms_per_unit"] * b["units"] - a["cpu_ms_per_unit"] * a["units"])
                                              / 1000 / dn, 3)}
    out["pool_units_per_s_on_idle_cores"] = round((os.cpu_count() or 1) * 1000 / out["run_cpu_ms_per_unit"], 1)
    if a["driver_peak_rss_mb"] and b["driver_peak_rss_mb"]:
        out["driver_kb_per_unit"] = round(1024 * (b["driver_peak_rss_mb"] - a["driver_peak_rss_mb"]) / dn, 3)
    target = 100_000 if a["root"] == "local" else 10_000
    for name in ("noop_rerun", "dry_run", "status", "digest", "check"):
        per = (b[f"{name}_cpu_s"] - a[f"{name}_cpu_s"]) / dn
        out[f"{name}_cpu_ms_per_unit"] = round(1000 * per, 4)
        out[f"{name}_cpu_s_at_{target}"] = round(b[f"{name}_cpu_s"] + per * (target - b["units"]), 1)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--units", default="1000,10000", help="comma-separated unit counts (local root)")
    ap.add_argument("--s3-units", default="", help="comma-separated unit counts on a local S3 server's bucket")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="hgscale"))
    env = dict(os.environ, HOMEGRASP_CACHE=str(work / "cache"), PYTHONPATH=str(REPO), OMP_NUM_THREADS="1")
    result: dict = {"cores": os.cpu_count(), "runs": []}

    def counts(text: str) -> list[int]:
        return [int(x) for x in text.split(",") if x.strip()]

    try:
        for n in counts(args.units):
            root = work / f"root-{n}"
            result["runs"].append(measure(str(root), n, args.workers, env))
            shutil.rmtree(root, ignore_errors=True)
            print(f"  {json.dumps(result['runs'][-1])}", file=sys.stderr, flush=True)
        if counts(args.s3_units):
            with LocalS3Server(log=work / "moto.log") as server:
                bucket = server.make_bucket("homegrasp-scale")
                os.environ.update(server.env())  # this process reads the run log from the bucket
                for n in counts(args.s3_units):
                    result["runs"].append(measure(f"{bucket}/root-{n}", n, args.workers, {**env, **server.env()},
                                                  log=work / "moto.log"))
                    print(f"  {json.dumps(result['runs'][-1])}", file=sys.stderr, flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    local = [r for r in result["runs"] if r["root"] == "local"]
    if len(local) > 1 and local[0]["driver_peak_rss_mb"] and local[-1]["driver_peak_rss_mb"]:
        result["driver_rss_growth_mb"] = round(local[-1]["driver_peak_rss_mb"] - local[0]["driver_peak_rss_mb"], 1)
    for kind in ("local", "s3"):
        runs = [r for r in result["runs"] if r["root"] == kind]
        if len(runs) > 1:
            result[f"marginal_{kind}"] = marginal(runs[0], runs[-1])
    text = json.dumps(result, indent=1)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    print("engine scale: " + "; ".join(
        f"{r['units']} units ({r['root']}): driver {r['driver_peak_rss_mb']} MB, {r['units_per_s']} units/s "
        f"({r['cpu_ms_per_unit']} CPU-ms/unit: {r['units_per_s_on_idle_cores']} units/s on idle cores), no-op re-run "
        f"{r['noop_rerun_s']} s, dry-run {r['dry_run_s']} s, status {r['status_s']} s, digest {r['digest_s']} s, "
        f"check {r['check_s']} s, load {r['load_before'][0]}->{r['load_after'][0]}"
        + (f", requests: run {r['run_requests']}, no-op re-run {r['noop_rerun_requests']}, dry-run "
           f"{r['dry_run_requests']}, status {r['status_requests']}, digest {r['digest_requests']}, check "
           f"{r['check_requests']}" if "check_requests" in r else "")
        for r in result["runs"])
        + (f"; driver RSS +{result['driver_rss_growth_mb']} MB" if "driver_rss_growth_mb" in result else "")
        + "".join(f"; marginal {k.removeprefix('marginal_')}: {json.dumps(v)}" for k, v in result.items()
                  if k.startswith("marginal_")))


if __name__ == "__main__":
    main()
