"""Benchmark of object preparation and grasp sampling on 20 objects of mixed sets.

Measures: median s/object for ``prepare_object`` with a cold and a warm CoACD cache,
grasps/s of ``grasp_table`` (default preset: 120 grasps/object), and ε_FC evaluations/s
(perturbed copies scored per second, sampling included). Prints a JSON document and a
one-line summary; ``--out FILE`` also writes the JSON there.

    OMP_NUM_THREADS=1 .venv/bin/python bench/objects.py [--out bench/objects.json]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from homegrasp.object_sets import resolve_set
from homegrasp.pipeline.io.objects import read_hulls
from homegrasp.schemas.config import load_config
from homegrasp.stages.objects.grasp_sampling import grasp_table, load_prepared_mesh
from homegrasp.stages.objects.object_preparation import prepare_object, write_prepared

MIX = (("procedural-household", 8), ("blocks", 4), ("pybullet-random", 4), ("pybullet-household", 4))


def _household(n: int):
    # duck and teddy come with V-HACD pieces; bunny and torus need CoACD
    wanted = ("duck", "teddy", "bunny", "torus")
    return [e for e in resolve_set("pybullet-household") if e.name in wanted][:n]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    cfg = load_config("default")
    entries = []
    for name, n in MIX:
        entries += _household(n) if name == "pybullet-household" else resolve_set(name, n)
    work = Path(tempfile.mkdtemp(prefix="hg-bench-objects-"))
    cache = work / "cache"
    counts: dict[str, float] = {}

    def count(k, v=1):
        counts[k] = counts.get(k, 0) + v

    cold, warm, grasp_s, n_grasps, n_evals = [], [], [], 0, 0
    per_object = []
    for i, e in enumerate(entries):
        t = time.perf_counter()
        rec, files = prepare_object(e, cfg, cache, count)
        cold.append(time.perf_counter() - t)
        t = time.perf_counter()
        prepare_object(e, cfg, cache, count)
        warm.append(time.perf_counter() - t)
        unit = work / e.id
        unit.mkdir()
        write_prepared(unit, rec, files)
        rng = np.random.Generator(np.random.PCG64(i))
        t = time.perf_counter()
        table = grasp_table(e.id, load_prepared_mesh(unit), read_hulls(unit), cfg, rng)
        grasp_s.append(time.perf_counter() - t)
        n_grasps += len(table)
        n_evals += table.summary.n_eps_evaluations
        per_object.append({"id": e.id, "decomposition": rec.decomposition, "n_hulls": rec.n_hulls,
                           "prepare_cold_s": round(cold[-1], 3), "prepare_warm_s": round(warm[-1], 3),
                           "grasps": len(table), "grasp_s": round(grasp_s[-1], 3),
                           "difficulty": table.summary.difficulty, "complexity": rec.complexity})
    result = {
        "objects": len(entries),
        "prepare_median_s_cold": float(np.median(cold)),
        "prepare_median_s_warm": float(np.median(warm)),
        "prepare_total_s_cold": float(np.sum(cold)),
        "grasps_per_s": n_grasps / float(np.sum(grasp_s)),
        "eps_fc_evaluations_per_s": n_evals / float(np.sum(grasp_s)),
        "grasps_total": n_grasps,
        "coacd_decompositions": counts.get("coacd_decompositions", 0),
        "coacd_cache_hits": counts.get("coacd_cache_hits", 0),
        "per_object": per_object,
    }
    text = json.dumps(result, indent=1, sort_keys=True)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")
    print(f"objects: {len(entries)} objects, prepare median {result['prepare_median_s_cold']:.2f} s cold / "
          f"{result['prepare_median_s_warm']:.2f} s warm, {result['grasps_per_s']:.0f} grasps/s, "
          f"{result['eps_fc_evaluations_per_s']:.0f} eps_FC evaluations/s, "
          f"{result['coacd_decompositions']:.0f} CoACD runs")


if __name__ == "__main__":
    main()
