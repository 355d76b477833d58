"""Unit write throughput to an S3-compatible server on loopback vs a local directory, and
objects per unit.

One unit = one scene shard (SHARD_LAYOUT, image stacks zarr-3 sharded, zstd level of the
default config) of ``--images`` noisy-depth images of ``--height`` x ``--width`` px,
written by ``pipeline.io.shards.write_shard`` into the unit's private attempt directory
and committed by ``Store.commit``: a rename + done record on a local root; upload under an
attempt prefix + conditional done record on the bucket (moto's standalone server, started
here as its own process on 127.0.0.1 and stopped at the end). Both are measured in the
same run, so the figure to quote is the ratio. Prints JSON and a one-line summary.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from homegrasp.pipeline.io.shards import write_shard
from homegrasp.pipeline.store import ObjectStore, Store, digest_dir, open_store
from homegrasp.pipeline.testing import LocalS3Server
from homegrasp.schemas import SCHEMA_VERSION
from homegrasp.schemas.config.engine import StoreConfig
from homegrasp.schemas.records import DoneRecord
from homegrasp.schemas.shard import SceneRecord, ShardAttrs


def shard_arrays(rng: np.random.Generator, n: int, h: int, w: int, grasps_per_image: int = 200) -> dict:
    """Arrays of one shard: ``n`` images (depth in m, camera frame) with noise like a Kinect's."""
    depth = (1.0 + 0.3 * np.sin(np.linspace(0, 6, w))[None, None, :] * np.ones((n, h, 1))).astype(np.float32)
    noisy = (depth + rng.normal(0, 0.002, depth.shape)).astype(np.float32)
    g = n * grasps_per_image
    q = rng.normal(size=(g, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1
    return {
        "scenes/object_offsets": np.array([0, 1]), "scenes/object_pose": np.eye(4)[None],
        "scenes/object_scale": np.array([1.0]),
        "images/depth_clean": depth, "images/depth_noisy": noisy,
        "images/segmentation": (depth > 1.1).astype(np.uint16) * 3,
        "images/intrinsics": np.tile(np.array([[500.0, 0, w / 2], [0, 500.0, h / 2], [0, 0, 1]]), (n, 1, 1)),
        "images/T_world_cam": np.tile(np.eye(4), (n, 1, 1)), "images/scene_index": np.zeros(n, np.int32),
        "images/grasp_offsets": np.arange(n + 1) * grasps_per_image,
        "grasps/uv": rng.integers(0, min(h, w), (g, 2)).astype(np.int32), "grasps/quat_cam": q.astype(np.float32),
        "grasps/tcp_cam": rng.uniform(0, 1, (g, 3)).astype(np.float32),
        "grasps/width": rng.uniform(0.01, 0.08, g).astype(np.float32), "grasps/success": rng.random(g) < 0.3,
        "grasps/psi": rng.uniform(0, 1.5, g).astype(np.float32), "grasps/beta": rng.uniform(0, 3, g).astype(np.float32),
        "grasps/contact_depth": rng.uniform(0.9, 1.1, g).astype(np.float32),
        "grasps/eps_fc": rng.uniform(0, 1, g).astype(np.float32), "grasps/instance": np.zeros(g, np.int32),
        "grasps/grasp_index": np.arange(g, dtype=np.int32), "grasps/run_index": np.zeros(g, np.int16),
        "grasps/orientation_index": np.zeros(g, np.int16), "grasps/outcomes": np.full((g, 12), 4, np.uint8),
        "grasps/noisy_valid": np.ones(g, bool),
    }


def write_units(store: Store, units: int, n: int, h: int, w: int) -> dict:
    """Write and commit ``units`` shards; returns seconds (write, commit), bytes, objects/unit."""
    cfg = StoreConfig()
    t_write = t_commit = 0.0
    nbytes = 0
    for u in range(units):
        key = f"train-{u:05d}"
        arrays = shard_arrays(np.random.default_rng(u), n, h, w)
        attrs = ShardAttrs(schema_version=SCHEMA_VERSION, unit_key=key, image_width=w, image_height=h,
                           scenes=[SceneRecord(scene_id=f"{key}-0", split="train", furniture_id="t", seed_entropy=[u],
                                               object_ids=["o"], n_objects_requested=1)])
        t0 = time.perf_counter()
        tmp = store.new_tmp_dir("scenes.simulate", key)
        tmp.rmdir()
        write_shard(tmp, arrays, attrs, cfg)
        t1 = time.perf_counter()
        nbytes += sum(p.stat().st_size for p in tmp.rglob("*") if p.is_file())
        files = sum(1 for p in tmp.rglob("*") if p.is_file())
        rec = DoneRecord(stage="scenes.simulate", key=key, fingerprint="bench", digest=digest_dir(tmp),
                         seed_entropy=[u])
        t2 = time.perf_counter()
        assert store.commit(tmp, rec) == "committed"
        t3 = time.perf_counter()
        t_write += t1 - t0
        t_commit += t3 - t2
    return {"write_s": t_write, "commit_s": t_commit, "bytes": nbytes, "objects_per_unit": files + 1}  # + done record


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--units", type=int, default=6)
    ap.add_argument("--images", type=int, default=32)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="hgbench-s3"))
    out: dict = {"units": args.units, "images_per_unit": args.images, "image_px": [args.height, args.width]}
    try:
        with LocalS3Server(log=tmp / "moto.log") as server:
            os.environ.update(server.env())
            bucket = server.make_bucket("bench")
            for name, root in (("local_dir", str(tmp / "root")), ("s3_loopback", f"{bucket}/root")):
                store = open_store(root, cache_dir=tmp / "cache")
                r = write_units(store, args.units, args.images, args.height, args.width)
                if isinstance(store, ObjectStore):
                    rel = store.unit_relpath("scenes.simulate", "train-00000")
                    r["objects_in_bucket_per_unit"] = len(store.fs.find(store.location(rel))) + 1
                total = r["write_s"] + r["commit_s"]
                out[name] = {**{k: round(v, 3) if isinstance(v, float) else v for k, v in r.items()},
                             "MB_per_s_commit": round(r["bytes"] / 1e6 / r["commit_s"], 1),
                             "MB_per_s_write_and_commit": round(r["bytes"] / 1e6 / total, 1),
                             "units_per_s": round(args.units / total, 2)}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    loc, s3 = out["local_dir"], out["s3_loopback"]
    out["ratio_s3_vs_local_units_per_s"] = round(s3["units_per_s"] / loc["units_per_s"], 3)
    text = json.dumps(out, indent=1)
    print(text)
    if args.out:
        args.out.write_text(text)
    print(f"object store: {s3['units_per_s']} units/s to S3 on loopback vs {loc['units_per_s']} to a local dir "
          f"(x{out['ratio_s3_vs_local_units_per_s']}); upload {s3['MB_per_s_commit']} MB/s of "
          f"{s3['bytes'] / 1e6 / args.units:.1f} MB/unit; {s3['objects_in_bucket_per_unit']} objects per unit")


if __name__ == "__main__":
    main()
