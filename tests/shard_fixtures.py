"""A small, valid, hand-built scene shard (and root) for checker and reader tests."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from homegrasp.pipeline.engine import write_root_attrs
from homegrasp.pipeline.io.furniture import ANNOTATION_FILE
from homegrasp.pipeline.io.zarr_groups import write_group
from homegrasp.pipeline.store import Store, digest_dir, open_store
from homegrasp.schemas import SCHEMA_VERSION
from homegrasp.schemas.config import load_config
from homegrasp.schemas.conventions import make_transform
from homegrasp.schemas.records import DoneRecord
from homegrasp.schemas.shard import SHARD_LAYOUT, SceneRecord, ShardAttrs

H, W = 24, 32


def shard_arrays(rng: np.random.Generator) -> tuple[dict, ShardAttrs]:
    n_img, n_inst = 3, 2
    counts = [2, 3, 0]
    G = sum(counts)
    # Camera looking along +y, x-axis horizontal: R_world_cam columns = (x, y, z) of the camera.
    R = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
    T = np.stack([make_transform(R, [0.0, -1.0 - 0.1 * i, 1.2]) for i in range(n_img)])
    seg = np.zeros((n_img, H, W), np.uint16)
    seg[:, 10:14, 10:20] = 3
    seg[:, 15:20, 5:9] = 4
    seg[:, 20:, :] = 2
    depth = np.where(seg > 0, 1.0, 0.0).astype(np.float32) + rng.uniform(0, 0.01, (n_img, H, W)).astype(np.float32)
    q = rng.normal(size=(G, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1
    outcomes = np.full((G, 12), 4, np.uint8)
    success = np.array([True, False, True, False, False])
    oi = np.array([0, 3, 11, 2, 5], np.int16)
    outcomes[success, oi[success]] = 0
    arrays = {
        "scenes/object_offsets": np.array([0, n_inst]),
        "scenes/object_pose": np.stack([make_transform(np.eye(3), [0.1 * i, 0.0, 0.75]) for i in range(n_inst)]),
        "scenes/object_scale": np.array([0.9, 1.1]),
        "images/depth_clean": depth,
        "images/depth_noisy": depth,
        "images/segmentation": seg,
        "images/intrinsics": np.tile(np.array([[30.0, 0, 16], [0, 30.0, 12], [0, 0, 1]]), (n_img, 1, 1)),
        "images/T_world_cam": T,
        "images/scene_index": np.zeros(n_img, np.int32),
        "images/grasp_offsets": np.concatenate([[0], np.cumsum(counts)]),
        "grasps/uv": np.array([[12, 11], [15, 12], [6, 16], [7, 18], [18, 13]], np.int32),
        "grasps/quat_cam": q.astype(np.float32),
        "grasps/tcp_cam": rng.uniform(-0.1, 1.0, (G, 3)).astype(np.float32),
        "grasps/width": rng.uniform(0.01, 0.07, G).astype(np.float32),
        "grasps/success": success,
        "grasps/psi": rng.uniform(0, 1.5, G).astype(np.float32),
        "grasps/beta": rng.uniform(0, 3.0, G).astype(np.float32),
        "grasps/contact_depth": rng.uniform(0.9, 1.1, G).astype(np.float32),
        "grasps/eps_fc": rng.uniform(0, 1, G).astype(np.float32),
        "grasps/instance": np.array([0, 0, 1, 1, 0], np.int32),
        "grasps/grasp_index": np.array([0, 1, 2, 3, 4], np.int32),
        "grasps/run_index": np.zeros(G, np.int16),
        "grasps/orientation_index": oi,
        "grasps/outcomes": outcomes,
        "grasps/noisy_valid": np.ones(G, bool),
    }
    attrs = ShardAttrs(schema_version=SCHEMA_VERSION, unit_key="train-00000", image_width=W, image_height=H,
                       scenes=[SceneRecord(scene_id="train-00000-0", split="train", furniture_id="table-000",
                                           seed_entropy=[1, 2, 3], object_ids=["blocks--a", "blocks--b"],
                                           n_objects_requested=3)])
    return arrays, attrs


def _commit(store: Store, stage: str, key: str, write) -> None:
    tmp = store.new_tmp_dir(stage, key)
    write(tmp)
    store.commit(tmp, DoneRecord(stage=stage, key=key, fingerprint="f" * 64, digest=digest_dir(tmp),
                                 seed_entropy=[0]))


def _furniture_unit(d: Path) -> None:
    """A valid ``furniture.annotate`` unit: the committed table-000 annotation, placeholder mesh files."""
    text = (Path(__file__).resolve().parents[1] / "furniture_annotations" / "table-000.json").read_text()
    (d / ANNOTATION_FILE).write_text(text)
    ann = json.loads(text)
    for name in (ann["files"]["urdf"], ann["files"]["visual"]):
        (d / name).write_text("fixture")


def build_valid_root(root: Path, arrays: dict | None = None, attrs: ShardAttrs | None = None) -> Path:
    """A root with two fake objects, one furniture unit and one shard; returns the shard path."""
    store = open_store(root)
    write_root_attrs(store, load_config("tiny"), ["objects.prepare", "furniture.annotate", "scenes.simulate"])
    for oid in ("blocks--a", "blocks--b"):
        _commit(store, "objects.prepare", oid, lambda d: (d / "marker.txt").write_text("fixture"))
    _commit(store, "furniture.annotate", "table-000", _furniture_unit)
    a, t = shard_arrays(np.random.Generator(np.random.PCG64(0)))
    arrays = a if arrays is None else arrays
    attrs = t if attrs is None else attrs
    _commit(store, "scenes.simulate", "train-00000",
            lambda d: (d.rmdir(), write_group(d, SHARD_LAYOUT, arrays, attrs.model_dump(mode="json"))))
    return store.unit_dir("scenes.simulate", "train-00000")
