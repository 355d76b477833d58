"""The driver at many units (issue 21, item 5): a synthetic plugin stage of trivial units
(``tests/scale_stages.py``: one small JSON file per unit), so only the engine is measured.

For each unit count of ``--units`` (default 1000,10000; the issue's figures are 1,000 vs
100,000): ``homegrasp run`` with ``--workers`` pool workers (the driver's peak RSS, polled
as ``VmHWM`` of the driver process alone, and the dispatch rate = units / stage seconds of
the run log), then on the committed root the times of a no-op re-run, ``run --dry-run``,
``status``, ``digest`` and ``check --stage-plugin``. Prints JSON and one summary line.

    OMP_NUM_THREADS=1 .venv/bin/python bench/engine_scale.py [--units 1000,10000] [--workers 2] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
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


def _timed(env: dict, cmd: list[str], ok: tuple[int, ...] = (0,)) -> tuple[float, float | None, str]:
    """Run ``cmd``; returns (wall seconds, the process's peak RSS in MiB, stdout)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    peak = None
    while proc.poll() is None:
        peak = _vm_hwm_mb(proc.pid) or peak
        time.sleep(0.1)
    out, err = proc.communicate()
    wall = time.perf_counter() - t0
    if proc.returncode not in ok:
        raise RuntimeError(f"{' '.join(cmd)} exited {proc.returncode}:\n{out[-2000:]}\n{err[-2000:]}")
    return wall, peak, out


def _stage_seconds(root: Path) -> float | None:
    for log in sorted((root / "_homegrasp" / "logs").glob("*.jsonl")):
        for line in log.read_text().splitlines():
            ev = json.loads(line)
            if ev.get("event") == "stage_end" and ev.get("stage") == STAGE and ev.get("ran"):
                return float(ev["seconds"])
    return None


def measure(work: Path, units: int, workers: int) -> dict:
    root = work / f"root-{units}"
    env = dict(os.environ, HOMEGRASP_SCALE_UNITS=str(units), HOMEGRASP_CACHE=str(work / "cache"),
               PYTHONPATH=str(REPO), OMP_NUM_THREADS="1")
    run = ["run", "--preset", "tiny", "--out", str(root), "--stages", STAGE, "--stage-plugin", str(PLUGIN),
           "--workers", str(workers)]
    wall, peak, _ = _timed(env, _command(*run))
    stage_s = _stage_seconds(root)
    out = {"units": units, "workers": workers, "run_s": round(wall, 2),
           "driver_peak_rss_mb": round(peak, 1) if peak else None,
           "stage_s": round(stage_s, 2) if stage_s else None,
           "units_per_s": round(units / stage_s, 1) if stage_s else None}
    for name, args in (("noop_rerun_s", run), ("dry_run_s", [*run, "--dry-run"]),
                       ("status_s", ["status", str(root), "--stage-plugin", str(PLUGIN)]),
                       ("digest_s", ["digest", str(root)]),
                       ("check_s", ["check", str(root), "--stage-plugin", str(PLUGIN)])):
        out[name] = round(_timed(env, _command(*args))[0], 2)
    shutil.rmtree(root, ignore_errors=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--units", default="1000,10000", help="comma-separated unit counts")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="hgscale"))
    result: dict = {"cores": os.cpu_count(), "runs": []}
    try:
        for n in (int(x) for x in args.units.split(",") if x.strip()):
            result["runs"].append(measure(work, n, args.workers))
            print(f"  {json.dumps(result['runs'][-1])}", file=sys.stderr, flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    runs = result["runs"]
    if len(runs) > 1 and runs[0]["driver_peak_rss_mb"] and runs[-1]["driver_peak_rss_mb"]:
        result["driver_rss_growth_mb"] = round(runs[-1]["driver_peak_rss_mb"] - runs[0]["driver_peak_rss_mb"], 1)
    text = json.dumps(result, indent=1)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    print("engine scale: " + "; ".join(
        f"{r['units']} units: driver {r['driver_peak_rss_mb']} MB, {r['units_per_s']} units/s, no-op re-run "
        f"{r['noop_rerun_s']} s, status {r['status_s']} s, digest {r['digest_s']} s, check {r['check_s']} s"
        for r in runs))


if __name__ == "__main__":
    main()
