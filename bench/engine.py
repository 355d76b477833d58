"""Engine overhead per unit (in-process, local pool, Ray) and the time of a no-op re-run.

Uses the toy stages of tests/engine_stages.py (microseconds of work per unit), so
the time measured is the engine's: planning, seeding, commit, done records, IPC.
Prints JSON and a one-line summary.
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
PLUGIN = REPO / "tests" / "engine_stages.py"


def _run(root: Path, units: int, *extra: str) -> float:
    env = dict(os.environ, HOMEGRASP_TOY_UNITS=str(units), PYTHONPATH=str(REPO), RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER="0",
               HOMEGRASP_CACHE=str(root.parent / "cache"))
    cmd = [sys.executable, "-m", "homegrasp.cli", "run", "--preset", "tiny", "--out", str(root), "--stages",
           "toy.numbers", "--stage-plugin", str(PLUGIN), *extra]
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=REPO, env=env, check=True, capture_output=True, text=True)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--units", type=int, default=200)
    ap.add_argument("--no-ray", action="store_true")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="hgbench"))
    out: dict = {"units": args.units}
    try:
        modes = [("inprocess", ("--workers", "1")), ("local2", ("--workers", "2"))]
        if not args.no_ray:
            modes.append(("ray_local", ("--executor", "ray", "--workers", "2")))
        for name, flags in modes:
            small = _run(tmp / f"{name}-small", 1, *flags)  # start-up cost (interpreter, pool, Ray init)
            big = _run(tmp / f"{name}-big", args.units, *flags)
            noop = _run(tmp / f"{name}-big", args.units, *flags)
            out[name] = {"startup_s": round(small, 3), "total_s": round(big, 3),
                         "overhead_ms_per_unit": round(1000 * (big - small) / max(args.units - 1, 1), 2),
                         "noop_rerun_s": round(noop, 3)}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    text = json.dumps(out, indent=1)
    print(text)
    if args.out:
        args.out.write_text(text)
    parts = [f"{k}: {v['overhead_ms_per_unit']} ms/unit, no-op re-run {v['noop_rerun_s']} s"
             for k, v in out.items() if isinstance(v, dict)]
    print(f"engine overhead ({args.units} units): " + "; ".join(parts))


if __name__ == "__main__":
    main()
