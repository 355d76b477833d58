"""Grasp test (Algorithm 5.2): the fast design vs ``reference_mode`` on identical grasps.

1. Modes: a temporary dataset root built by the real engine (``objects.prepare``,
   ``objects.grasps`` with ε_FC-scored grasps, ``furniture.annotate`` with procedural
   tables and shelves; ``bench.grasp_scenes.BENCH_OVERRIDES``), then seeded scenes built
   with the scene stage's own code (``furniture_site``, ``scene_drop.drop_objects``,
   ``instance_grasps``: sampled grasps drawn without replacement, moved by the drop scale
   and settled pose), alternating tables and shelves. Objects (``--object-set``): ``mesh``
   (default; asymmetric meshes: pybullet duck, teddy, bunny, torus, mug, the procedural
   mugs and the OCRTOC scans of ../shared/data when present, manifests written into the
   temporary directory) or ``builtin`` (procedural household shapes and blocks). Both
   designs test the same grasps; reported: tested orientations per CPU-second in each
   mode and their ratio, successes per mode, per-orientation agreement over the tested
   (not too_wide) orientations (target >= 98 %), positive agreement = orientations both
   modes call a success / orientations either calls one (target >= 90 %), per-grasp
   (any success) agreement (target >= 97 %), outcome histograms, and every disagreement.
2. Steps: the real ``scenes.simulate`` stage (tiny preset objects/furniture, a few scenes)
   run through the engine; CPU-seconds per scene by step from its ``cpu_s.*`` counters.
3. Memory: peak RSS after 10 vs 100 scenes of a cheap setup (table + 3 blocks, a tester
   per scene, a few trials each) in one process.

Prints one summary line and writes JSON (``--out``, default bench/results/grasp_test.json).

    OMP_NUM_THREADS=1 .venv/bin/python bench/grasp_test.py [--scenes 6] [--objects 5] [--grasps 4] [--workers 2]
        [--object-set mesh|builtin] [--data DIR] [--step-scenes 0] [--memory-scenes 0]
    OMP_NUM_THREADS=1 .venv/bin/python bench/grasp_test.py --grippers pal,pal-urdf,robotiq-2f85 [--scenes 6] ...
    OMP_NUM_THREADS=1 .venv/bin/python bench/grasp_test.py --hulls bounded,fast [--max-per-set 3] [--scenes 6] ...

4. Grippers (``--grippers``): the mode part's scenes and grasps tested (fast design) with each
   named gripper preset; per gripper the outcome shares, positive rate (per orientation and per
   grasp) and the per-orientation agreement with the first, with the outcome pairs that differ.
5. Hulls (``--hulls bounded,fast``): one root per hull decomposition (``HULL_OVERRIDES``: the
   configured ladder; the old default, ``coacd_refine: []`` and ``hull_tighten: false``), the same
   scene seeds tested (fast design) in each: physics trials, CPU-ms and steps per trial and its
   ratio to the first, outcome shares and positive rate per orientation.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))

from homegrasp.schemas.config.grasp_test import GraspTestConfig  # noqa: E402
from homegrasp.schemas.gripper import GRIPPER_PRESETS  # noqa: E402
from homegrasp.schemas.outcomes import OUTCOME_NAMES, Outcome  # noqa: E402


def _rng(*words: int) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(list(words))))


def run_mode(scene, grasps: dict, reference: bool, seed: int, gripper=GRIPPER_PRESETS["pal"]) -> dict:
    from homegrasp.stages.scenes.grasp_testing import GraspTester

    cfg = GraspTestConfig(reference_mode=reference)
    cpu = {"prefilter": 0.0, "physics": 0.0, "world_build": 0.0}
    counters: dict[str, int] = {}
    outcomes = []
    t0 = time.process_time()
    with GraspTester(scene, gripper, cfg) as tester:
        setup = time.process_time() - t0
        for inst, (T, w) in sorted(grasps.items()):
            r = tester.test(inst, T, w, _rng(seed, inst))
            outcomes.append(r.outcomes)
            for k, v in r.cpu_s.items():
                cpu[k] += v
            for k, v in r.counters.items():
                counters[k] = counters.get(k, 0) + int(v)
    out = np.concatenate(outcomes) if outcomes else np.zeros((0, cfg.orientations), np.uint8)
    return {"outcomes": out, "cpu_s": cpu, "setup_cpu_s": setup, "counters": counters}


# --hulls: the objects' collision hulls; "fast" is the old default (the fast profile's hulls or
# the source pieces as they are: no refinement, no tightening), "bounded" the configured ladder
HULL_OVERRIDES: dict[str, dict] = {"bounded": {}, "fast": {"coacd_refine": [], "hull_tighten": False}}


def _mode_config(root: Path, objects: str, max_per_set: int | None = None, hulls: str = "bounded"):
    from bench.grasp_scenes import BENCH_OVERRIDES, bench_config, mesh_manifests, mesh_overrides

    overrides = mesh_overrides(mesh_manifests(root.parent / "object_sets")) if objects == "mesh" else dict(BENCH_OVERRIDES)
    if objects == "mesh" and max_per_set is not None:  # fewer scans per set (prepared ones are kept: the key leaves it out)
        overrides["objects"] = overrides["objects"] | {"max_per_set": max_per_set}
    overrides["objects"] = overrides["objects"] | HULL_OVERRIDES[hulls]
    return bench_config(overrides)


_OPEN: dict = {}  # per process: (root, objects) -> the opened dataset


def scene_job(root: str, objects: str, index: int, n_objects: float, n_grasps: int, seed: int) -> dict:
    """Build scene ``index`` and test its grasps in both modes (one process; picklable result)."""
    from bench.grasp_scenes import build_scene, open_dataset

    key = (root, objects)
    if key not in _OPEN:
        _OPEN.clear()
        _OPEN[key] = open_dataset(Path(root), _mode_config(Path(root), objects))
    data = _OPEN[key]
    category = "table" if index % 2 == 0 else "shelf"
    bs = build_scene(data, index, category, _rng(seed, index), n_objects, n_grasps)
    res = {m: run_mode(bs.scene, bs.grasps, m == "reference", seed) for m in ("fast", "reference")}
    object_of = {o.instance: o.object_id for o in bs.scene.objects}
    return {"category": category, "furniture_key": bs.furniture_key, "lambda_o": bs.lambda_o,
            "furniture_boxes": int(len(bs.scene.furniture.box_sizes)), "drop_cpu_s": bs.drop_cpu_s,
            "object_ids": [o.object_id for o in bs.scene.objects],
            "owners": [(int(inst), object_of[inst], int(bs.picks[inst][k]))
                       for inst, (T, _) in sorted(bs.grasps.items()) for k in range(len(T))],
            "res": res}


def bench_modes(tmp: Path, n_scenes: int, n_objects: float, n_grasps: int, seed: int, workers: int = 2,
                objects: str = "mesh", data_root: Path | None = None, jobs: int = 1) -> dict:
    import concurrent.futures
    import multiprocessing

    from bench.grasp_scenes import build_dataset, open_dataset

    root = data_root if data_root is not None else tmp / "data" / "root"
    config = _mode_config(root, objects)
    dataset = build_dataset(root, config, workers=workers)
    data = open_dataset(root, config)
    dataset |= {"split": "train", "object_sets": [Path(x).stem for x in config.objects.sets],
                "objects": sorted(c.object_id for c in data.inputs.objects),
                "furniture": {c: [k for k, _ in v] for c, v in sorted(data.by_category.items())}}
    print(f"  dataset: {dataset['units']} units in {dataset['seconds']} s", file=sys.stderr, flush=True)
    per_scene, disagreements = [], []
    totals = {m: {"orientations": 0, "cpu_s": 0.0} for m in ("fast", "reference")}
    agree_orient, n_orient, agree_grasp, n_grasp = 0, 0, 0, 0
    both_success, either_success = 0, 0
    success = {"fast": 0, "reference": 0}
    hist = {m: np.zeros(len(Outcome), np.int64) for m in ("fast", "reference")}
    args = [(str(root), objects, i, n_objects, n_grasps, seed) for i in range(n_scenes)]
    if jobs > 1:  # scenes in worker processes; each measures its own CPU seconds
        pool = concurrent.futures.ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn"))
        results = pool.map(scene_job, *zip(*args))
    else:
        pool, results = None, (scene_job(*a) for a in args)
    for i, job in enumerate(results):
        category, res = job["category"], job["res"]
        row = {"scene": i, "category": category, "furniture": job["furniture_key"],
               "furniture_boxes": job["furniture_boxes"], "lambda_o": job["lambda_o"],
               "objects": len(job["object_ids"]), "object_ids": job["object_ids"],
               "grasps": int(len(res["fast"]["outcomes"])), "drop_cpu_s": round(job["drop_cpu_s"], 3)}
        a, b = res["fast"]["outcomes"], res["reference"]["outcomes"]
        tested = a != Outcome.TOO_WIDE
        for m in ("fast", "reference"):
            n_tested = int(tested.sum())
            cpu = sum(res[m]["cpu_s"].values())  # prefilter, physics and (fast mode) world_build
            totals[m]["orientations"] += n_tested
            totals[m]["cpu_s"] += cpu
            hist[m] += np.bincount(res[m]["outcomes"].ravel(), minlength=len(Outcome))
            row[m] = {"orientations": n_tested, "cpu_s": {k: round(v, 3) for k, v in res[m]["cpu_s"].items()},
                      "setup_cpu_s": round(res[m]["setup_cpu_s"], 3), "counters": res[m]["counters"],
                      "orientations_per_cpu_s": round(n_tested / cpu, 2) if cpu > 0 else None}
        sa, sb = a == Outcome.SUCCESS, b == Outcome.SUCCESS
        row["successes"] = {"fast": int(sa.sum()), "reference": int(sb.sum()), "both": int((sa & sb).sum())}
        both_success += int((sa & sb).sum())
        either_success += int((sa | sb).sum())
        success["fast"] += int(sa.sum())
        success["reference"] += int(sb.sum())
        # Per orientation over the tested ones (too_wide is the same width rule in both modes).
        row["agreement_orientation"] = float((a == b)[tested].mean()) if tested.any() else 1.0
        row["agreement_grasp"] = float(((a == 0).any(1) == (b == 0).any(1)).mean()) if a.size else 1.0
        agree_orient += int((a == b)[tested].sum())
        n_orient += int(tested.sum())
        agree_grasp += int(((a == 0).any(1) == (b == 0).any(1)).sum())
        n_grasp += len(a)
        for g, o in np.argwhere(a != b):
            inst, object_id, grasp_row = job["owners"][g]
            disagreements.append({"scene": i, "grasp": int(g), "orientation": int(o), "instance": inst,
                                  "object": object_id, "grasp_row": grasp_row,
                                  "fast": OUTCOME_NAMES[int(a[g, o])], "reference": OUTCOME_NAMES[int(b[g, o])]})
        per_scene.append(row)
        print(f"  scene {i} ({category} {job['furniture_key']}, {row['objects']} objects): {row['grasps']} grasps, "
              f"fast {row['fast']['orientations_per_cpu_s']}/s, "
              f"reference {row['reference']['orientations_per_cpu_s']}/s, agree {row['agreement_orientation']:.3f}, "
              f"successes {row['successes']}", file=sys.stderr, flush=True)
    if pool is not None:
        pool.shutdown()
    rate = {m: totals[m]["orientations"] / totals[m]["cpu_s"] if totals[m]["cpu_s"] else 0.0 for m in totals}
    return {
        "dataset": dataset,
        "scenes": per_scene,
        "orientations_per_cpu_s": {m: round(v, 2) for m, v in rate.items()},
        "speedup": round(rate["fast"] / rate["reference"], 2) if rate["reference"] else None,
        "agreement_orientation": agree_orient / n_orient if n_orient else 1.0,
        "agreement_grasp": agree_grasp / n_grasp if n_grasp else 1.0,
        "agreement_positive": both_success / either_success if either_success else None,
        "orientations": n_orient,
        "tested_orientations": totals["fast"]["orientations"],
        "grasps": n_grasp,
        "successes": success | {"both": both_success, "either": either_success},
        "outcome_histogram": {m: {OUTCOME_NAMES[k]: int(v) for k, v in enumerate(h)} for m, h in hist.items()},
        "disagreements": disagreements,
    }


def gripper_job(root: str, objects: str, index: int, n_objects: float, n_grasps: int, seed: int,
                grippers: tuple[str, ...], max_per_set: int | None = None) -> dict:
    """Build scene ``index`` and test its grasps (fast design) with each gripper (one process)."""
    from bench.grasp_scenes import build_scene, open_dataset
    from homegrasp.schemas.gripper import gripper_from_config

    key = (root, objects)
    if key not in _OPEN:
        _OPEN.clear()
        _OPEN[key] = open_dataset(Path(root), _mode_config(Path(root), objects, max_per_set))
    category = "table" if index % 2 == 0 else "shelf"
    bs = build_scene(_OPEN[key], index, category, _rng(seed, index), n_objects, n_grasps)
    res = {g: run_mode(bs.scene, bs.grasps, False, seed, gripper_from_config(g)) for g in grippers}
    object_of = {o.instance: o.object_id for o in bs.scene.objects}
    return {"category": category, "owners": [(int(inst), object_of[inst]) for inst, (T, _) in sorted(bs.grasps.items())
                                             for _ in range(len(T))], "res": res}


def bench_grippers(tmp: Path, n_scenes: int, n_objects: float, n_grasps: int, seed: int, workers: int,
                   objects: str, data_root: Path | None, grippers: tuple[str, ...],
                   max_per_set: int | None = None) -> dict:
    """The same scenes and grasps tested with each gripper (issue 23): outcome shares, positive
    rate per orientation and per grasp, and the per-orientation agreement of every gripper with
    the first (which outcome pairs make the differences, per object)."""
    from bench.grasp_scenes import build_dataset

    root = data_root if data_root is not None else tmp / "data" / "root"
    build_dataset(root, _mode_config(root, objects, max_per_set), workers=workers)
    outcomes: dict[str, list[np.ndarray]] = {g: [] for g in grippers}
    owners: list[str] = []
    cpu = {g: 0.0 for g in grippers}
    for i in range(n_scenes):
        job = gripper_job(str(root), objects, i, n_objects, n_grasps, seed, grippers, max_per_set)
        owners += [o for _, o in job["owners"]]
        for g in grippers:
            outcomes[g].append(job["res"][g]["outcomes"])
            cpu[g] += sum(job["res"][g]["cpu_s"].values())
        print(f"  scene {i} ({job['category']}): {len(job['owners'])} grasps", file=sys.stderr, flush=True)
    ref = grippers[0]
    out: dict = {"grippers": list(grippers), "scenes": n_scenes, "per_gripper": {}}
    a = np.concatenate(outcomes[ref])
    owner = np.array(owners)
    for g in grippers:
        b = np.concatenate(outcomes[g])
        tested = b != Outcome.TOO_WIDE
        hist = np.bincount(b[tested].ravel(), minlength=len(Outcome))
        row = {"grasps": int(len(b)), "tested_orientations": int(tested.sum()),
               "positive_rate_orientation": float((b == Outcome.SUCCESS)[tested].mean()) if tested.any() else None,
               "positive_rate_grasp": float((b == Outcome.SUCCESS).any(1).mean()) if len(b) else None,
               "outcome_shares": {OUTCOME_NAMES[k]: round(float(v) / max(1, int(tested.sum())), 4)
                                  for k, v in enumerate(hist) if v},
               "cpu_s": round(cpu[g], 1)}
        both = tested & (a != Outcome.TOO_WIDE)
        row[f"agreement_with_{ref}"] = float((a == b)[both].mean()) if both.any() else None
        pairs: dict[str, int] = {}
        by_object: dict[str, int] = {}
        for gi, o in np.argwhere((a != b) & both):
            key = f"{OUTCOME_NAMES[int(a[gi, o])]} -> {OUTCOME_NAMES[int(b[gi, o])]}"
            pairs[key] = pairs.get(key, 0) + 1
            by_object[str(owner[gi])] = by_object.get(str(owner[gi]), 0) + 1
        row["differences"] = dict(sorted(pairs.items(), key=lambda kv: -kv[1]))
        row["differences_by_object"] = dict(sorted(by_object.items(), key=lambda kv: -kv[1]))
        out["per_gripper"][g] = row
    return out


def bench_hulls(tmp: Path, n_scenes: int, n_objects: float, n_grasps: int, seed: int, workers: int,
                objects: str, data_root: Path | None, hulls: tuple[str, ...], max_per_set: int | None = None) -> dict:
    """Physics cost per trial with each hull decomposition (issue 20): one dataset root per
    ``hulls`` entry (``HULL_OVERRIDES``; same objects, grasps sampled on each root's own prepared
    objects), the same scene seeds dropped and tested (fast design, pal gripper) in each. Per
    hull setting: hull counts of the objects, physics trials, their CPU-s (``cpu_s.physics``),
    ms and steps per trial, outcome shares of the tested orientations, positive rate; and each
    setting's ms per trial over the first's (the scenes differ a little: the drop settles on
    each root's hulls)."""
    from bench.grasp_scenes import build_dataset, build_scene, open_dataset
    from homegrasp.pipeline.io.objects import read_object
    from homegrasp.pipeline.store import open_store

    base = data_root if data_root is not None else tmp / "data" / "root"
    out: dict = {"hulls": list(hulls), "scenes": n_scenes, "per_hulls": {}}
    for h in hulls:
        root = base.parent / f"{base.name}-{h}"
        config = _mode_config(root, objects, max_per_set, h)
        build_dataset(root, config, workers=workers)
        data = open_dataset(root, config)
        store = open_store(root)
        used = {c.object_id for c in data.inputs.objects}
        n_hulls = {k: read_object(store.unit_dir("objects.prepare", k)).n_hulls
                   for k in store.committed_keys("objects.prepare") if k in used}
        cpu = {"prefilter": 0.0, "physics": 0.0, "world_build": 0.0}
        counters: dict[str, int] = {}
        hist = np.zeros(len(Outcome), np.int64)
        grasps = 0
        for i in range(n_scenes):
            category = "table" if i % 2 == 0 else "shelf"
            bs = build_scene(data, i, category, _rng(seed, i), n_objects, n_grasps)
            res = run_mode(bs.scene, bs.grasps, False, seed)
            for k, v in res["cpu_s"].items():
                cpu[k] += v
            for k, v in res["counters"].items():
                counters[k] = counters.get(k, 0) + v
            hist += np.bincount(res["outcomes"].ravel(), minlength=len(Outcome))
            grasps += len(res["outcomes"])
        trials = counters.get("physics_trials", 0)
        tested = int(hist.sum() - hist[Outcome.TOO_WIDE])
        out["per_hulls"][h] = {
            "objects": len(n_hulls), "hulls_total": int(sum(n_hulls.values())), "n_hulls": dict(sorted(n_hulls.items())),
            "grasps": grasps, "tested_orientations": tested, "physics_trials": int(trials),
            "physics_steps": int(counters.get("physics_steps", 0)),
            "cpu_s": {k: round(v, 3) for k, v in cpu.items()},
            "ms_per_trial": round(1000 * cpu["physics"] / trials, 3) if trials else None,
            "steps_per_trial": round(counters.get("physics_steps", 0) / trials, 1) if trials else None,
            "positive_rate_orientation": round(float(hist[Outcome.SUCCESS]) / tested, 4) if tested else None,
            "outcome_shares": {OUTCOME_NAMES[k]: round(float(v) / max(1, tested), 4) for k, v in enumerate(hist)
                               if v and k != Outcome.TOO_WIDE}}
        print(f"  hulls {h}: {trials} trials, {out['per_hulls'][h]['ms_per_trial']} ms/trial, "
              f"{out['per_hulls'][h]['hulls_total']} hulls", file=sys.stderr, flush=True)
    first = out["per_hulls"][hulls[0]]["ms_per_trial"]
    for h in hulls:
        ms = out["per_hulls"][h]["ms_per_trial"]
        out["per_hulls"][h][f"ms_per_trial_over_{hulls[0]}"] = round(ms / first, 3) if ms and first else None
    return out


def bench_steps(tmp: Path, n_scenes: int) -> dict:
    """Run the real pipeline (tiny preset) and average the scenes stage's CPU counters per scene."""
    out = tmp / "run"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    overrides = ["--set", f"scenes.scenes_per_split.train={n_scenes}", "--set", "scenes.scenes_per_split.val=0",
                 "--set", "scenes.scenes_per_split.test=0"]
    cmd = [str(REPO / ".venv" / "bin" / "homegrasp"), "run", "--preset", "tiny", "--out", str(out), "--workers", "1",
           "--stages", "objects.prepare,objects.grasps,furniture.annotate,scenes.simulate"]
    proc = subprocess.run(cmd + overrides, cwd=REPO, env=env, capture_output=True, text=True)
    if proc.returncode != 0:  # older CLI without --set: run the preset as it is
        proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True)
    done = sorted((out / "_homegrasp" / "done" / "scenes.simulate").glob("*.json"))
    if proc.returncode != 0 or not done:
        return {"error": (proc.stderr or proc.stdout)[-2000:]}
    sums: dict[str, float] = {}
    scenes = 0
    for path in done:
        counters = json.loads(path.read_text())["counters"]
        scenes += int(counters.get("scenes", 1))
        for k, v in counters.items():
            if k.startswith("cpu_s.") or k.startswith("grasp_test."):
                sums[k] = sums.get(k, 0.0) + float(v)
    per_scene = {k.removeprefix("cpu_s."): round(v / max(scenes, 1), 4) for k, v in sorted(sums.items())
                 if k.startswith("cpu_s.")}
    counts = {k: int(v) for k, v in sorted(sums.items()) if k.startswith("grasp_test.")}
    return {"preset": "tiny", "scenes": scenes, "cpu_s_per_scene": per_scene, "grasp_test_counters": counts}


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def bench_memory(tmp: Path, n_scenes: int) -> dict:
    """Peak RSS after 10 and after ``n_scenes`` cheap scenes, each with its own tester."""
    from homegrasp.stages.scenes.grasp_testing import GraspTester
    from homegrasp.stages.sim.scene_model import PlacedObject, SettledScene

    from scenes_fixtures import cube_object, table

    furniture = table(tmp / "mem")
    cands = [cube_object(tmp / "mem", f"c{k}", e) for k, e in enumerate((0.05, 0.04, 0.06))]
    R = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
    marks = {}
    for s in range(n_scenes):
        rng = _rng(7, s)
        objs = []
        for k, c in enumerate(cands):
            T = np.eye(4)
            T[:3, 3] = (-0.2 + 0.2 * k + rng.uniform(-0.02, 0.02), rng.uniform(-0.1, 0.1), 0.7 + c.hulls[0][:, 2].max())
            objs.append(PlacedObject(instance=k, object_id=c.object_id, urdf_path=c.urdf_path, scale=1.0,
                                     T_world_obj=T, hulls=c.hulls, mass_kg=c.mass_kg))
        scene = SettledScene(scene_id=f"mem{s}", furniture=furniture, objects=tuple(objs))
        with GraspTester(scene, GRIPPER_PRESETS["pal"], GraspTestConfig()) as tester:
            for o in objs:
                G = np.eye(4)
                G[:3, :3] = R
                G[:3, 3] = o.T_world_obj[:3, 3]
                tester.test(o.instance, G[None], np.array([0.05]), rng)
        if s + 1 in (10, n_scenes):
            marks[s + 1] = round(_peak_rss_mb(), 1)
    return {"peak_rss_mb": {str(k): v for k, v in marks.items()},
            "growth_mb": round(marks[n_scenes] - marks[10], 1) if 10 in marks else None}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=6)
    ap.add_argument("--objects", type=float, default=5.0,
                    help="expected objects per scene (Poisson mean; <= 0: the furniture unit's own lambda_o)")
    ap.add_argument("--grasps", type=int, default=4, help="grasps per object")
    ap.add_argument("--step-scenes", type=int, default=4)
    ap.add_argument("--memory-scenes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2, help="engine workers for the benchmark dataset")
    ap.add_argument("--object-set", choices=("mesh", "builtin"), default="mesh",
                    help="mesh: asymmetric meshes (pybullet duck/teddy/bunny/torus/mug, procedural mugs, OCRTOC "
                         "scans of ../shared/data when present); builtin: procedural household + blocks")
    ap.add_argument("--jobs", type=int, default=1, help="processes testing scenes in parallel (CPU is per process)")
    ap.add_argument("--data", type=Path, default=None,
                    help="keep the benchmark dataset in this directory (re-runs skip its committed units)")
    ap.add_argument("--out", type=Path, default=REPO / "bench" / "results" / "grasp_test.json")
    ap.add_argument("--grippers", default="",
                    help="comma-separated gripper presets (e.g. pal,pal-urdf,robotiq-2f85): test the same scenes and "
                         "grasps with each (fast design) and compare them with the first, instead of the modes")
    ap.add_argument("--max-per-set", type=int, default=None,
                    help="with --grippers / --hulls: at most this many objects of each mesh set (default: the bench's 40)")
    ap.add_argument("--hulls", default="",
                    help="comma-separated hull decompositions (bounded,fast: the configured ladder, the old default): "
                         "the physics cost per trial of the same scene seeds with each, instead of the modes")
    args = ap.parse_args()
    if args.hulls:
        hulls = tuple(args.hulls.split(","))
        unknown = sorted(set(hulls) - set(HULL_OVERRIDES))
        if unknown:
            sys.exit(f"unknown --hulls {unknown}; known: {list(HULL_OVERRIDES)}")
        with tempfile.TemporaryDirectory(prefix="homegrasp_bench_grasp_") as tmp:
            data_root = args.data.resolve() / "root" if args.data is not None else None
            res = bench_hulls(Path(tmp), args.scenes, args.objects, args.grasps, args.seed, args.workers,
                              args.object_set, data_root, hulls, args.max_per_set)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"config": vars(args) | {"out": args.out.name, "data": None}, "hulls": res},
                                       indent=1, sort_keys=True, default=str) + "\n")
        print("grasp_test hulls: " + "; ".join(
            f"{h} {r['hulls_total']} hulls, {r['physics_trials']} trials, {r['ms_per_trial']} ms/trial "
            f"(x{r[f'ms_per_trial_over_{hulls[0]}']}), pr {r['positive_rate_orientation']}, "
            f"pose_collides {r['outcome_shares'].get('pose_collides', 0.0)}" for h, r in res["per_hulls"].items()))
        return
    if args.grippers:
        with tempfile.TemporaryDirectory(prefix="homegrasp_bench_grasp_") as tmp:
            data_root = args.data.resolve() / "root" if args.data is not None else None
            res = bench_grippers(Path(tmp), args.scenes, args.objects, args.grasps, args.seed, args.workers,
                                 args.object_set, data_root, tuple(args.grippers.split(",")), args.max_per_set)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"config": vars(args) | {"out": args.out.name, "data": None}, "grippers": res},
                                       indent=1, sort_keys=True, default=str) + "\n")
        for g, row in res["per_gripper"].items():
            print(f"{g}: {row['tested_orientations']} tested orientations, positive {row['positive_rate_orientation']:.4f} "
                  f"per orientation / {row['positive_rate_grasp']:.4f} per grasp, agreement with {res['grippers'][0]} "
                  f"{row['agreement_with_' + res['grippers'][0]]:.4f}; shares {row['outcome_shares']}; "
                  f"differences {row['differences']}")
        return
    with tempfile.TemporaryDirectory(prefix="homegrasp_bench_grasp_") as tmp:
        tmp = Path(tmp)
        data_root = args.data.resolve() / "root" if args.data is not None else None
        modes = bench_modes(tmp, args.scenes, args.objects, args.grasps, args.seed, args.workers, args.object_set,
                            data_root, args.jobs)
        steps = bench_steps(tmp, args.step_scenes) if args.step_scenes > 0 else {}
        memory = bench_memory(tmp, args.memory_scenes) if args.memory_scenes >= 10 else {"peak_rss_mb": None}
    result = {"config": vars(args) | {"out": args.out.name, "data": None}, "modes": modes, "steps": steps,
              "memory": memory}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1, sort_keys=True) + "\n")
    pos = modes["agreement_positive"]
    print(f"grasp_test: {len(modes['scenes'])} {args.object_set} scenes, {modes['tested_orientations']} tested "
          f"orientations, successes fast {modes['successes']['fast']} / reference {modes['successes']['reference']} "
          f"/ both {modes['successes']['both']}; fast {modes['orientations_per_cpu_s']['fast']} vs reference "
          f"{modes['orientations_per_cpu_s']['reference']} orientations/CPU-s (x{modes['speedup']}); agreement "
          f"{100 * modes['agreement_orientation']:.2f} % per orientation, "
          f"{'n/a' if pos is None else f'{100 * pos:.2f} %'} positive (both/either), "
          f"{100 * modes['agreement_grasp']:.2f} % per grasp; peak RSS {memory['peak_rss_mb']} MB")


if __name__ == "__main__":
    main()
