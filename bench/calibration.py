"""Calibration against the thesis (issue 20, item 4): one factor at a time, same scenes and seeds.

Each ablation is a dataset root built by the real engine (``objects.prepare``,
``objects.grasps``, ``furniture.annotate``, ``scenes.simulate``; the default preset's
furniture, seed and constants, ``--scenes`` train scenes) that differs from its base in one
factor:

- object set: ``builtin`` (the default preset's sets: procedural household, blocks,
  pybullet household) / ``ocrtoc`` (the 20 OCRTOC visual meshes of ``../shared/data``,
  decomposed by our CoACD; skipped without ``../shared``) / ``meshes`` (pybullet's mug,
  duck and bunny and the procedural mug ``004-mug``, the issue's concave test objects);
- mass rule: ``density`` (the sets' own densities; OCRTOC 500 kg/m³) / ``thesis`` (the
  thesis's rule for YCB objects: the YCB set's mass table, ``YCB_MASS_KG``; OCRTOC objects
  that are not YCB objects keep the density);
- hull decomposition: ``bounded`` (``objects.coacd_refine``: fast, then fine, finer, finest until
  p99 <= 2 mm / max <= 4 mm, each candidate also tightened) / ``fast`` (the old default:
  ``coacd_refine: []`` and ``hull_tighten: false``);
- gripper friction: ``scenes.grasp_test.gripper_friction`` 1.0 (default) / 0.5.

Per ablation, from the committed shards (``stages.dataset.dataset_stats.headline``, the
numbers of ``homegrasp stats``): visible grasps and positives per image, pr, outcome shares,
objects per m², images per m³; per object: visible records, positive rate and the
``pose_collides`` share of its tested orientations; the grasp test's physics cost per
trial (``cpu_s.physics`` / ``grasp_test.physics_trials`` of the scene units' done records)
and the objects' hull counts and deviations, per object with its ``objects.prepare`` CPU-s and
CoACD decompositions / cache hits of this ablation's run (0 / 0 where the unit was not re-run). The summary gives each factor's effect on pr
(ablation minus its base). One CoACD cache for all ablations (``--cache``), so a mesh is
decomposed once per profile.

Prints a JSON document and one summary line; ``--out FILE`` also writes the JSON there.

    OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python bench/calibration.py [--scenes 2] [--only a,b]
        [--cache DIR] [--data DIR] [--out FILE] [--ocrtoc-names mug,bowl]
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bench.hull_bound import OCRTOC_DIR, ocrtoc_visual_manifest  # noqa: E402
from homegrasp.object_sets import write_set_manifests  # noqa: E402
from homegrasp.pipeline.io.dataset_root import SCENES_STAGE, committed_shards  # noqa: E402
from homegrasp.pipeline.io.objects import read_object  # noqa: E402
from homegrasp.pipeline.io.shards import open_shard, read_all_grasps, read_shard_attrs  # noqa: E402
from homegrasp.pipeline.store import open_store  # noqa: E402
from homegrasp.pipeline.testing import run_stages_for_test  # noqa: E402
from homegrasp.registry import REGISTRY  # noqa: E402
from homegrasp.schemas.config import load_config  # noqa: E402
from homegrasp.schemas.outcomes import Outcome  # noqa: E402
from homegrasp.stages.dataset.dataset_stats import compute_stats, headline  # noqa: E402
from homegrasp.stages.scenes.scene_simulation import list_units  # noqa: E402

STAGES = ["objects.prepare", "objects.grasps", "furniture.annotate", "scenes.simulate"]

# The YCB object set's masses (kg; Calli et al. 2015, Table 1) for the OCRTOC objects that are
# YCB objects: the thesis's mass rule for YCB (its reference code reads the set's table).
YCB_MASS_KG = {"cracker_box": 0.411, "sugar_box": 0.514, "pudding_box": 0.187, "gelatin_box": 0.097,
               "bleach_cleanser": 1.131, "mug": 0.118, "bowl": 0.147, "pitcher": 0.178, "power_drill": 0.895,
               "scissors": 0.082, "large_clamp": 0.125, "plastic_banana": 0.066, "plastic_apple": 0.068,
               "spoon": 0.030}

# name -> (object set, mass rule, hulls, gripper friction); the first of each object set is its
# base; they run in this order (scene-only changes first, so little is recomputed)
ABLATIONS: dict[str, tuple[str, str, str, float]] = {
    "builtin": ("builtin", "density", "bounded", 1.0),
    "builtin/friction-0.5": ("builtin", "density", "bounded", 0.5),
    "builtin/fast-hulls": ("builtin", "density", "fast", 1.0),
    "ocrtoc": ("ocrtoc", "density", "bounded", 1.0),
    "ocrtoc/friction-0.5": ("ocrtoc", "density", "bounded", 0.5),
    "ocrtoc/thesis-mass": ("ocrtoc", "thesis", "bounded", 1.0),
    "ocrtoc/fast-hulls": ("ocrtoc", "density", "fast", 1.0),
    "meshes": ("meshes", "density", "bounded", 1.0),
    "meshes/fast-hulls": ("meshes", "density", "fast", 1.0),
}
FACTOR = {1: "mass rule", 2: "hull decomposition", 3: "gripper friction"}


def _mesh_manifests(directory: Path) -> list[str]:
    """pybullet's mug, duck and bunny and the procedural mug (the issue's concave objects): four
    objects, so that two scenes draw each of them (procedural-household's first 9 names hold one
    mug, ``004-mug``, the built-in set's; with 90 its ten mugs filled the scenes and left the
    pybullet meshes out)."""
    sets = {
        "cal-pybullet": {"name": "cal-pybullet",
                         "source": {"kind": "pybullet_data", "files": {"mug": "objects/mug.urdf", "duck": "duck_vhacd.urdf",
                                                                       "bunny": "bunny.obj"}},
                         "scale": {"rule": "factor", "factor": 1.0, "factors": {"bunny": 0.06}},
                         "mass": {"rule": "density", "density": 400.0},
                         "split": {"rule": "explicit", "train": ["mug", "duck", "bunny"]}},
        "cal-pmug": {"name": "cal-pmug", "source": {"kind": "builtin", "generator": "procedural-household", "count": 9},
                     "scale": {"rule": "keep"}, "mass": {"rule": "density", "density": 500.0},
                     "exclude": ["*-box", "*-can", "*-bottle", "*-cup", "*-bowl", "*-plate", "*-tube", "*-tool"],
                     "split": {"rule": "hash", "fractions": [1.0, 0.0, 0.0]}},
    }
    return write_set_manifests(directory, sets)


def ablation_config(name: str, work: Path, scenes: int, ocrtoc_names: list[str] | None = None):
    """The configuration of ablation ``name``: the default preset, train split, ``scenes`` scenes
    (``ocrtoc_names``: only these OCRTOC meshes; None: all 20)."""
    objects, mass, hulls, friction = ABLATIONS[name]
    obj: dict = {}
    if objects == "ocrtoc":
        rule = ({"rule": "table", "table": YCB_MASS_KG, "density": 500.0} if mass == "thesis"
                else {"rule": "density", "density": 500.0})
        obj = {"sets": [ocrtoc_visual_manifest(work / "sets" / mass, mass=rule, names=ocrtoc_names)], "max_per_set": None}
    elif objects == "meshes":
        obj = {"sets": _mesh_manifests(work / "sets" / "meshes"), "max_per_set": 8}
    if hulls == "fast":  # the old default: the fast profile's hulls (or the source pieces) as they are
        obj["coacd_refine"] = []
        obj["hull_tighten"] = False
    return load_config("default", overrides={
        "run": {"split": "train"}, "objects": obj,
        "scenes": {"scenes_per_split": {"train": scenes, "val": 0, "test": 0},
                   "grasp_test": {"gripper_friction": friction}}})


def per_object(root: Path) -> dict[str, dict]:
    """object id -> visible records, positive rate, pose_collides share of its tested orientations."""
    store = open_store(root)
    acc: dict[str, list[int]] = {}
    for keys in committed_shards(root).values():
        for key in keys:
            group = open_shard(store.unit_dir(SCENES_STAGE, key))
            scenes = read_shard_attrs(group).scenes
            g = read_all_grasps(group)
            scene_index = np.asarray(group["images/scene_index"][...])
            offsets = np.asarray(group["images/grasp_offsets"][...], dtype=np.int64)
            rec_scene = np.repeat(scene_index, np.diff(offsets))
            ids = [scenes[s].object_ids[i] for s, i in zip(rec_scene, g["instance"])]
            outcomes = np.asarray(g["outcomes"])
            for oid, ok, row in zip(ids, g["success"], outcomes):
                a = acc.setdefault(oid, [0, 0, 0, 0])
                a[0] += 1
                a[1] += int(ok)
                a[2] += int((row == Outcome.POSE_COLLIDES).sum())
                a[3] += int((row != Outcome.TOO_WIDE).sum())
    return {oid: {"records": a[0], "pr": round(a[1] / a[0], 4),
                  "pose_collides": round(a[2] / a[3], 4) if a[3] else None} for oid, a in sorted(acc.items())}


def physics_cost(root: Path) -> dict:
    done = open_store(root).done_records(SCENES_STAGE)
    c = {k: sum(r.counters.get(k, 0.0) for r in done.values())
         for k in ("cpu_s.physics", "grasp_test.physics_trials", "grasp_test.physics_steps")}
    trials = c["grasp_test.physics_trials"]
    return {"physics_cpu_s": round(c["cpu_s.physics"], 2), "physics_trials": int(trials),
            "ms_per_trial": round(1000 * c["cpu_s.physics"] / trials, 3) if trials else None,
            "steps_per_trial": round(c["grasp_test.physics_steps"] / trials, 1) if trials else None}


def hull_summary(root: Path) -> dict:
    store = open_store(root)
    keys = store.committed_keys("objects.prepare")
    recs = [read_object(store.unit_dir("objects.prepare", k)) for k in keys]
    done = store.done_records("objects.prepare")
    per = {}
    for k, r in zip(keys, recs):
        c = done[k].counters if k in done else {}
        d = r.hull_deviation
        per[k] = {"n_hulls": r.n_hulls, "decomposition": r.decomposition,
                  "p99_mm": round(1000 * d.p99_m, 2) if d else None, "max_mm": round(1000 * d.max_m, 2) if d else None,
                  "prepare_cpu_s": round(c.get("cpu_s.total", 0.0), 2),
                  "coacd_decompositions": int(c.get("coacd_decompositions", 0)),
                  "coacd_cache_hits": int(c.get("coacd_cache_hits", 0)),
                  "hull_notes": [n for n in r.notes if "hull" in n]}
    dev = [r.hull_deviation for r in recs if r.hull_deviation is not None]
    p99 = np.array([d.p99_m for d in dev]) * 1000
    mx = np.array([d.max_m for d in dev]) * 1000
    return {"objects": len(recs), "hulls_median": float(np.median([r.n_hulls for r in recs])),
            "hulls_total": int(sum(r.n_hulls for r in recs)),
            "p99_mm_median": round(float(np.median(p99)), 2) if len(p99) else None,
            "p99_mm_worst": round(float(p99.max()), 2) if len(p99) else None,
            "max_mm_worst": round(float(mx.max()), 2) if len(mx) else None,
            "within_bound": int(np.sum((p99 <= 2.0) & (mx <= 4.0))), "per_object": per}


def _cpu_s() -> float:
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def run_ablation(name: str, work: Path, data: Path, cache: Path, scenes: int,
                 ocrtoc_names: list[str] | None = None) -> dict:
    """Build ablation ``name`` in the root of its object set (``data/<set>``) and measure it.

    The ablations of one object set share a root, run one after another: the engine re-runs
    only what the changed factor touches (the scenes for the friction; objects, and the grasps
    of objects whose prepared files changed, for hulls and masses), so the furniture and the
    grasps of unchanged objects are computed once. Each ablation is measured right after
    its run."""
    config = ablation_config(name, work, scenes, ocrtoc_names)
    root = data / ABLATIONS[name][0]
    if (root / "_homegrasp").is_dir():  # the statistics read every committed shard of the root
        extra = sorted(set(open_store(root).committed_keys(SCENES_STAGE)) - set(list_units(config)))
        if extra:
            raise RuntimeError(f"{name}: {root} holds {len(extra)} scene unit(s) beyond --scenes {scenes} "
                               f"({', '.join(extra[:3])}, ...) from an earlier run; their labels would be counted: "
                               "run with the same --scenes or another --data")
    cpu, wall = _cpu_s(), time.perf_counter()
    report = run_stages_for_test(root, config, stages=STAGES, workers=1, cache_dir=cache, registry=REGISTRY)
    if report.failed:
        raise RuntimeError(f"{name}: {report.failed} units failed: "
                           + ", ".join(f"{s.name}: {s.failed}" for s in report.stages if s.failed))
    stats = {k: (round(v, 4) if isinstance(v, float) else v) for k, v in headline(compute_stats(root)).items()}
    return {"factors": dict(zip(("objects", "mass", "hulls", "gripper_friction"), ABLATIONS[name])),
            "cpu_s": round(_cpu_s() - cpu, 1), "wall_s": round(time.perf_counter() - wall, 1),
            "units_run": {s.name: s.ran for s in report.stages},
            "stats": stats, "physics": physics_cost(root), "hulls": hull_summary(root), "per_object": per_object(root)}


def effects(results: dict[str, dict]) -> list[dict]:
    """Each non-base ablation against the base of its object set: the factor it changes, Δpr,
    Δ positives / image, Δ visible / image; and the object sets against each other (Δpr)."""
    out = []
    for name, res in results.items():
        base = name.split("/")[0]
        if base == name or base not in results:
            continue
        changed = [FACTOR[i] for i in FACTOR if ABLATIONS[name][i] != ABLATIONS[base][i]]
        b, s = results[base]["stats"], res["stats"]
        out.append({"ablation": name, "factor": ", ".join(changed), "base": base,
                    "d_pr": round(s["pr"] - b["pr"], 4),
                    "d_positives_per_image": round(s["positives_per_image"] - b["positives_per_image"], 2),
                    "d_visible_per_image": round(s["visible_grasps_per_image"] - b["visible_grasps_per_image"], 2)})
    if "builtin" in results and "ocrtoc" in results:
        out.append({"ablation": "ocrtoc", "factor": "object set", "base": "builtin",
                    "d_pr": round(results["ocrtoc"]["stats"]["pr"] - results["builtin"]["stats"]["pr"], 4)})
    return out


def _write(path: Path, result: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(result, indent=1) + "\n")
    tmp.replace(path)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=2, help="train scenes per ablation (the same for every ablation)")
    ap.add_argument("--only", default=None, help="comma-separated ablation names (default: all)")
    ap.add_argument("--cache", type=Path, default=None, help="cache directory shared by the ablations")
    ap.add_argument("--data", type=Path, default=None, help="keep the roots (one per object set) here")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--ocrtoc-names", default=None,
                    help="comma-separated OCRTOC names (default: all 20; fewer where the CoACD budget is short)")
    args = ap.parse_args()
    ocrtoc_names = args.ocrtoc_names.split(",") if args.ocrtoc_names else None
    wanted = args.only.split(",") if args.only else list(ABLATIONS)
    unknown = sorted(set(wanted) - set(ABLATIONS))
    if unknown:
        sys.exit(f"unknown ablation(s) {unknown}; known: {list(ABLATIONS)}")
    names = [n for n in ABLATIONS if n in wanted]
    if not OCRTOC_DIR.is_dir():
        print(f"{OCRTOC_DIR} not found: OCRTOC ablations skipped", file=sys.stderr)
        names = [n for n in names if ABLATIONS[n][0] != "ocrtoc"]
    work = Path(tempfile.mkdtemp(prefix="hg-bench-calibration-"))
    data = args.data or work / "data"
    cache = args.cache or work / "cache"
    results: dict[str, dict] = {}
    for name in names:
        results[name] = run_ablation(name, work, data, cache, args.scenes, ocrtoc_names)
        s = results[name]["stats"]
        print(f"{name}: pr {s['pr']:.3f}, {s['visible_grasps_per_image']:.1f} visible / "
              f"{s['positives_per_image']:.1f} positive per image, {results[name]['cpu_s']} CPU-s",
              file=sys.stderr, flush=True)
        if args.out:  # after every ablation: a run stopped part-way keeps what it measured
            _write(args.out, {"scenes": args.scenes, "ocrtoc_names": ocrtoc_names, "ablations": results,
                              "effects": effects(results)})
    result = {"scenes": args.scenes, "ocrtoc_names": ocrtoc_names, "ablations": results, "effects": effects(results)}
    print(json.dumps(result, indent=1))
    if args.out:
        _write(args.out, result)
    print("calibration: " + "; ".join(f"{n} pr {r['stats']['pr']:.3f}" for n, r in results.items())
          + " | " + "; ".join(f"{e['factor']} ({e['ablation']}) Δpr {e['d_pr']:+.3f}" for e in result["effects"]))


if __name__ == "__main__":
    main()
