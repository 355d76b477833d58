"""Random-access speed of the GP-net+ view of training.loader.GraspDataset in one process.

Builds a synthetic root of hand-built 640 × 480 shards (tests/dataset_fixtures.make_shard,
written with the real zarr writer and done records) in a temporary directory, then
reads images in a seeded random order. Target (issue 5): >= 200 images/s.
Prints one summary line and writes JSON (``--out``, default bench/results/loader.json).

    .venv/bin/python bench/loader.py [--shards 4] [--images 16] [--reads 400]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))


def build_root(root: Path, n_shards: int, images: int, grasps: int) -> None:
    import zarr

    from homegrasp.pipeline.io.zarr_groups import write_group
    from homegrasp.schemas.shard import SHARD_LAYOUT

    from dataset_fixtures import make_shard

    rng = np.random.Generator(np.random.PCG64(0))
    zarr.open_group(str(root), mode="w", zarr_format=3).attrs["config"] = {"gripper": {"max_opening_m": 0.08}}
    done = root / "_homegrasp" / "done" / "scenes.simulate"
    done.mkdir(parents=True)
    for s in range(n_shards):
        key = f"train-{s:05d}"
        arrays, attrs = make_shard(rng, key, "train", n_scenes=images // 2, images_per_scene=2,
                                   grasps_per_image=grasps, H=480, W=640)
        write_group(root / "scenes.simulate" / key, SHARD_LAYOUT, arrays, attrs)
        (done / f"{key}.json").write_text("{}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--shards", type=int, default=4)
    ap.add_argument("--images", type=int, default=16, help="images per shard")
    ap.add_argument("--grasps", type=int, default=108, help="visible grasps per image (thesis: 108.6)")
    ap.add_argument("--reads", type=int, default=400)
    ap.add_argument("--out", default=str(REPO / "bench" / "results" / "loader.json"))
    args = ap.parse_args()
    from homegrasp.training.loader import GraspDataset

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "root"
        build_root(root, args.shards, args.images, args.grasps)
        t0 = time.perf_counter()
        ds = GraspDataset(str(root), "train")
        t_open = time.perf_counter() - t0
        order = np.random.Generator(np.random.PCG64(1)).integers(0, len(ds), args.reads)
        ds[int(order[0])]  # opens the shards' arrays once, as a long-running loader would
        t0, c0 = time.perf_counter(), time.process_time()
        for i in order:
            item = ds[int(i)]
        dt, dc = time.perf_counter() - t0, time.process_time() - c0
        load = os.getloadavg()[0]
    result = {"images_per_s": args.reads / dt, "images_per_cpu_s": args.reads / dc, "load_average_1min": load, "ms_per_image": 1e3 * dt / args.reads, "open_s": t_open,
              "reads": args.reads, "shards": args.shards, "images_per_shard": args.images,
              "grasps_per_image": args.grasps, "image_shape": list(item["input"].shape), "target_images_per_s": 200}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=1, sort_keys=True) + "\n")
    print(f"loader gpnetplus: {result['images_per_s']:.0f} images/s ({result['ms_per_image']:.2f} ms/image, "
          f"{args.reads / dc:.0f} per CPU-second, load {load:.1f}, 640x480, {args.grasps} grasps/image, "
          f"target 200) -> {args.out}")


if __name__ == "__main__":
    main()
