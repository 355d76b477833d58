"""Statistics of a tabletop dataset root (GP-net §4.3 / VG-dset §3.3) against the thesis.

Per stable pose (one scene of a tabletop shard): images, visible grasps per image,
positives; overall positive rate (thesis: VG-dset pr = 0.06 before sub-sampling,
GP-net 88.1 visible grasps per image); the (Ψ, β, φ) distributions of the visible grasp
records before and after the balancing stage's sub-sampling (thesis Fig. 3.5: counts and pr
per 5° β bin), read from the shards and the ``dataset.balance`` selection index.

Prints JSON (also written to ``--out``, default bench/results/tabletop_stats.json) and a
one-line summary. Without a tabletop dataset at ROOT it says so and exits 0.

    .venv/bin/python bench/tabletop_stats.py ROOT [--out FILE] [--view NAME] [--split train]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

SCENES = "scenes.simulate"


def _hist(values_deg: np.ndarray, success: np.ndarray, lo: float, hi: float, step: float) -> list[dict]:
    edges = np.arange(lo, hi + step / 2, step)
    n, _ = np.histogram(values_deg, edges)
    p, _ = np.histogram(values_deg[success], edges)
    return [{"lo": float(a), "hi": float(b), "n": int(c), "pr": (round(float(q) / c, 4) if c else None)}
            for a, b, c, q in zip(edges[:-1], edges[1:], n, p)]


def collect(root: Path, split: str, view: str) -> dict:
    from homegrasp.pipeline.io.balance import read_selection
    from homegrasp.pipeline.io.shards import open_shard, read_all_grasps, read_grasp_offsets, read_shard_attrs
    from homegrasp.pipeline.store import open_store
    from homegrasp.schemas.conventions import camera_inclination
    from homegrasp.stages.tabletop.tabletop_scenes import SUPPORT_ID

    store = open_store(root)
    poses: dict[str, dict] = {}
    cols: dict[str, list] = {k: [] for k in ("psi", "beta", "phi", "success", "shard", "row")}
    shard_keys = []
    for key in store.committed_keys(SCENES):
        shard = open_shard(store.unit_dir(SCENES, key))
        attrs = read_shard_attrs(shard)
        if not attrs.scenes or attrs.scenes[0].split != split or attrs.scenes[0].furniture_id != SUPPORT_ID:
            continue
        s = len(shard_keys)
        shard_keys.append(key)
        g = read_all_grasps(shard)
        off = read_grasp_offsets(shard)
        scene_of_image = np.asarray(shard["images/scene_index"][...])
        phi_img = camera_inclination(np.asarray(shard["images/T_world_cam"][...]))
        image_of_grasp = np.repeat(np.arange(len(off) - 1), np.diff(off))
        for k, rec in enumerate(attrs.scenes):
            imgs = np.flatnonzero(scene_of_image == k)
            m = np.isin(image_of_grasp, imgs)
            row = poses.setdefault(rec.scene_id, {"scene": rec.scene_id, "images": 0, "visible_grasps": 0,
                                                  "positives": 0})  # a pose may span units (images_per_unit)
            row["images"] += int(len(imgs))
            row["visible_grasps"] += int(m.sum())
            row["positives"] += int(g["success"][m].sum())
        cols["psi"].append(np.degrees(g["psi"].astype(np.float64)))
        cols["beta"].append(np.degrees(g["beta"].astype(np.float64)))
        cols["phi"].append(np.degrees(phi_img[image_of_grasp]))
        cols["success"].append(g["success"].astype(bool))
        cols["shard"].append(np.full(len(g["success"]), s))
        cols["row"].append(np.arange(len(g["success"])))
    if not poses:
        return {"skipped": f"no tabletop shard of split {split!r} under {root}"}
    c = {k: np.concatenate(v) for k, v in cols.items()}
    out = {"root": str(root), "split": split, "stable_poses": len(poses), "shards": len(shard_keys),
           "images": int(sum(p["images"] for p in poses.values())), "visible_grasps": int(len(c["success"])),
           "positives": int(c["success"].sum())}
    out["positive_rate"] = round(out["positives"] / max(out["visible_grasps"], 1), 4)
    out["images_per_pose"] = round(out["images"] / len(poses), 2)
    out["grasps_per_image"] = round(out["visible_grasps"] / max(out["images"], 1), 2)
    out["grasps_per_pose"] = round(out["visible_grasps"] / len(poses), 1)
    out["positives_per_image"] = round(out["positives"] / max(out["images"], 1), 2)
    out["per_pose"] = list(poses.values())

    def dists(mask: np.ndarray) -> dict:
        return {"n": int(mask.sum()), "pr": round(float(c["success"][mask].mean()), 4) if mask.any() else None,
                "beta": _hist(c["beta"][mask], c["success"][mask], 0, 180, 5),
                "psi": _hist(c["psi"][mask], c["success"][mask], 0, 180, 10),
                "phi": _hist(c["phi"][mask], c["success"][mask], 0, 90, 10)}

    out["before"] = dists(np.ones(len(c["success"]), dtype=bool))
    unit = store.unit_dir("dataset.balance", f"{view}.{split}")
    if f"{view}.{split}" in store.committed_keys("dataset.balance"):
        sel, battrs = read_selection(unit)
        remap = {battrs.shard_keys.index(k): i for i, k in enumerate(shard_keys) if k in battrs.shard_keys}
        keep = np.zeros(len(c["success"]), dtype=bool)
        base = np.concatenate([[0], np.cumsum([int((c["shard"] == i).sum()) for i in range(len(shard_keys))])])
        for sh, row in zip(sel["shard"], sel["grasp_row"]):
            keep[base[remap[int(sh)]] + int(row)] = True
        out["after"] = dists(keep)
        out["balance_view"] = view
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", type=Path)
    ap.add_argument("--out", type=Path, default=REPO / "bench" / "results" / "tabletop_stats.json")
    ap.add_argument("--view", default=None, help="Balanced view name (default: the root's balance.name).")
    ap.add_argument("--split", default="train")
    a = ap.parse_args()
    if not (a.root / "_homegrasp").is_dir():
        print(json.dumps({"skipped": f"no dataset at {a.root}"}))
        return 0
    view = a.view
    if view is None:
        from homegrasp.cli.options import root_config

        view = root_config(a.root).balance.name
    res = collect(a.root, a.split, view)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(res, indent=1) + "\n")
    print(json.dumps({k: v for k, v in res.items() if k != "per_pose"}))
    if "skipped" in res:
        print(f"tabletop_stats: skipped ({res['skipped']})")
        return 0
    after = res.get("after", {})
    print(f"tabletop_stats: {res['stable_poses']} poses, {res['images_per_pose']} images/pose, "
          f"{res['grasps_per_image']} visible grasps/image, pr {res['positive_rate']} before, "
          f"{after.get('n', '-')} records pr {after.get('pr', '-')} after sub-sampling")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
