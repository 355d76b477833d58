"""Invariants of one ``scenes.simulate`` shard that its layout (``schemas/shard.py``) cannot
express; the unit check the stage registers (``Stage.checks``). Each invariant is tested
here once, on the arrays the generic layout validation already read:

- one scene row per scene record, as many object ids as instance rows per scene;
- object and furniture ids resolvable among the committed ``objects.prepare`` and
  ``furniture.annotate`` units (inside a root; a tabletop scene stands on ``PLANE_SUPPORT_ID``);
- image scene indices in range; grasp pixels inside the image, at most one record per
  pixel of an image; grasp instances within the image's scene; the success flag equal
  to the outcome of the stored orientation; grasp indices within the object's grasp table;
- segmentation values of objects of the scene only;
- camera rotations orthonormal with the camera x-axis parallel to the floor.

Each violation is reported once, with its array path (relative to the shard) and the
first bad index.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from homegrasp.pipeline.check import CheckContext, first_bad
from homegrasp.pipeline.io.shards import open_shard, read_shard_attrs
from homegrasp.pipeline.io.zarr_groups import read_group
from homegrasp.schemas.outcomes import SEG_FIRST_OBJECT, Outcome
from homegrasp.schemas.shard import PLANE_SUPPORT_ID
from homegrasp.schemas.tolerances import ROTATION_ATOL

OBJECTS_STAGE = "objects.prepare"
GRASPS_STAGE = "objects.grasps"
FURNITURE_STAGE = "furniture.annotate"
NEED = ("scenes/object_offsets", "images/scene_index", "images/grasp_offsets", "grasps/uv", "grasps/instance",
        "grasps/success", "grasps/outcomes", "grasps/orientation_index", "images/T_world_cam",
        "images/segmentation")


def _grasp_count(ctx: CheckContext, object_id: str) -> tuple[int | None, str | None]:
    """(rows of the committed grasp table of ``object_id``, None); (None, None) without a root or a
    committed grasp unit of the object (nothing to compare with); (None, why) when the committed
    table cannot be read (the grasp unit's own check reports it in full)."""
    committed = ctx.committed(GRASPS_STAGE)
    if ctx.store is None or committed is None or object_id not in committed:
        return None, None
    memo = ctx.memo.setdefault(GRASPS_STAGE, {})
    if object_id not in memo:
        try:
            table = read_group(f"{ctx.store.unit_url(GRASPS_STAGE, object_id)}/grasps")  # metadata only
            memo[object_id] = (int(table["width"].shape[0]), None)
        except Exception as exc:  # any reason the table cannot be read is named in the violation
            memo[object_id] = None, f"{type(exc).__name__}: {exc}"
    return memo[object_id]


def check_shard(path: Path, d: dict[str, np.ndarray], ctx: CheckContext) -> list[tuple[str, Any, str]]:
    """The shard invariants above; ``d`` holds the shard's arrays by "group/array"."""
    out: list[tuple[str, Any, str]] = []
    try:
        attrs = read_shard_attrs(open_shard(path))
    except Exception as exc:  # the layout validation names the bad attribute; this says what is left unchecked
        return [("zarr.json", None, f"shard attributes unreadable ({type(exc).__name__}); shard invariants not checked")]
    if any(k not in d for k in NEED):
        return out
    n_scenes = len(attrs.scenes)
    obj_off = d["scenes/object_offsets"]
    if obj_off.size != n_scenes + 1:
        return [("scenes/object_offsets", None, f"{obj_off.size - 1} scenes, attributes list {n_scenes}")]
    counts = np.diff(obj_off)
    known, fknown = ctx.committed(OBJECTS_STAGE), ctx.committed(FURNITURE_STAGE)
    for s, rec in enumerate(attrs.scenes):
        if len(rec.object_ids) != counts[s]:
            out.append(("zarr.json", s, f"scene {rec.scene_id}: {len(rec.object_ids)} object ids, {counts[s]} poses"))
        if known is not None:
            for i, oid in enumerate(rec.object_ids):
                if oid not in known:
                    out.append(("zarr.json", (s, i), f"scene {rec.scene_id}: dangling object id {oid!r}"))
        if fknown is not None and rec.furniture_id not in fknown and rec.furniture_id != PLANE_SUPPORT_ID:
            out.append(("zarr.json", s, f"scene {rec.scene_id}: dangling furniture id {rec.furniture_id!r}"))
    scene_index = d["images/scene_index"]
    if (scene_index >= n_scenes).any():
        out.append(("images/scene_index", first_bad(scene_index >= n_scenes), f"scene index >= {n_scenes}"))
        return out
    H, W = attrs.image_height, attrs.image_width
    uv = d["grasps/uv"]
    outside = (uv[:, 0] >= W) | (uv[:, 1] >= H) | (uv < 0).any(axis=1)
    if outside.any():
        out.append(("grasps/uv", first_bad(outside), f"pixel outside the {W}x{H} image"))
    g_off = d["images/grasp_offsets"]
    if g_off.size == scene_index.size + 1 and g_off[-1] == uv.shape[0] and np.all(np.diff(g_off) >= 0):
        image_of_grasp = np.repeat(np.arange(scene_index.size), np.diff(g_off))
        if not outside.any() and uv.shape[0]:
            pix = (image_of_grasp.astype(np.int64) * H + uv[:, 1]) * W + uv[:, 0]
            _, first = np.unique(pix, return_index=True)
            dup = np.ones(pix.size, bool)
            dup[first] = False
            if dup.any():
                out.append(("grasps/uv", first_bad(dup), "two records on one pixel of one image"))
        n_obj = counts[scene_index[image_of_grasp]]
        inst = d["grasps/instance"]
        bad = inst >= n_obj
        if bad.any():
            out.append(("grasps/instance", first_bad(bad), "instance index beyond the scene's objects"))
        oi = d["grasps/orientation_index"].astype(np.int64)
        outc = d["grasps/outcomes"]
        if outc.size and (oi < outc.shape[1]).all():
            stored = outc[np.arange(outc.shape[0]), oi]
            bad = (stored == Outcome.SUCCESS) != d["grasps/success"]
            if bad.any():
                out.append(("grasps/success", first_bad(bad),
                            "success flag disagrees with the stored orientation's outcome"))
        gi = d.get("grasps/grasp_index")
        if gi is not None and ctx.store is not None and inst.size and not bad.any():
            # Grasp counts per instance row of the shard, then one vectorised comparison.
            oids = [oid for rec in attrs.scenes for oid in rec.object_ids]
            counted = {o: _grasp_count(ctx, o) for o in dict.fromkeys(oids)}
            counts_of = [counted[o][0] for o in oids]
            for o, (_, why) in counted.items():
                if why is not None:
                    out.append(("grasps/grasp_index", None, f"grasp indices of {o} not checked: its grasp table "
                                f"is unreadable ({why})"))
            limit = np.array([np.iinfo(np.int64).max if c is None else c for c in counts_of] or [0], dtype=np.int64)
            row = obj_off[scene_index[image_of_grasp]] + inst
            over = gi >= limit[row]
            if over.any():
                k = int(np.flatnonzero(over)[0])
                out.append(("grasps/grasp_index", k, f"grasp index {int(gi[k])} beyond the {int(limit[row[k]])} "
                            f"grasps of {oids[int(row[k])]}"))
    seg = d["images/segmentation"]
    if seg.size:
        max_seg = seg.reshape(seg.shape[0], -1).max(axis=1)
        bad = max_seg >= SEG_FIRST_OBJECT + counts[scene_index]
        if bad.any():
            out.append(("images/segmentation", first_bad(bad), "segment value of no object in the scene"))
    P = d.get("scenes/object_pose")
    if P is not None and P.size:
        not_rigid = (np.abs(np.einsum("nij,nkj->nik", P[:, :3, :3], P[:, :3, :3]) - np.eye(3)).max(axis=(1, 2)) > ROTATION_ATOL) \
            | (np.linalg.det(P[:, :3, :3]) < 0) | (np.abs(P[:, 3] - [0.0, 0.0, 0.0, 1.0]).max(axis=1) > 0)
        if not_rigid.any():
            out.append(("scenes/object_pose", first_bad(not_rigid), "object pose is not a rigid transform"))
    T = d["images/T_world_cam"]
    if T.size:
        R = T[:, :3, :3]
        ortho = np.abs(np.einsum("nij,nkj->nik", R, R) - np.eye(3)).max(axis=(1, 2)) > ROTATION_ATOL
        if ortho.any():
            out.append(("images/T_world_cam", first_bad(ortho), "rotation not orthonormal"))
        tilted = np.abs(R[:, 2, 0]) > ROTATION_ATOL
        if tilted.any():
            out.append(("images/T_world_cam", first_bad(tilted), "camera x-axis not parallel to the floor"))
    split = attrs.scenes[0].split if attrs.scenes else "?"
    ctx.count(split, "scenes", n_scenes)
    ctx.count(split, "images", int(scene_index.size))
    ctx.count(split, "grasps", int(uv.shape[0]))
    ctx.count(split, "positives", int(d["grasps/success"].sum()))
    return out
