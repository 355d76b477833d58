"""``homegrasp check --deep``: image–label consistency on a seeded sample of images.

For each sampled image (drawn without replacement over every committed
``scenes.simulate`` shard, ``np.random.default_rng(seed)``):

(a) every instance with at least ``min_visible_pixels`` segmentation pixels: its
    prepared visual mesh, placed at the stored ``T_world_object`` and scale and
    projected with the stored ``K`` and ``T_world_cam`` by our own z-buffer
    rasteriser (``label_consistency``, not the renderer that made the image),
    must cover ``min_coverage`` of those pixels, and where it is the nearest of the
    scene's rasterised objects its depth must agree with ``depth_clean`` within
    ``depth_tolerance_m`` on ``min_depth_share`` of them;
(b) both contacts of every visible grasp record (rebuilt from ``tcp_cam``,
    ``quat_cam`` and ``width``) lie within ``max_contact_distance_m`` of the visual
    mesh's surface at the stored pose, and equal the object's grasp-table row
    ``grasp_index`` moved by the stored pose and scale within the same distance;
(c) the nearer contact projects to the record's pixel and de-projects from
    ``depth_clean`` within the dataset's ``max_deprojection_error_m``.

Reported, not judged: ``hull_mm``, the signed distance (negative inside) of each contact
from the collision hulls at the stored pose -- how far the convex decomposition the
physics uses departs from the visual surface the grasps were sampled on.

Every violation names its shard array and index; per-object medians are collected for
the report.
"""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from homegrasp.pipeline.check import Violation
from homegrasp.pipeline.io.objects import read_grasps, read_hulls, read_visual_mesh
from homegrasp.pipeline.io.shards import (
    open_shard,
    read_grasp_offsets,
    read_grasps_of_image,
    read_image,
    read_scene_objects,
    read_shard_attrs,
)
from homegrasp.pipeline.io.zarr_groups import read_group
from homegrasp.pipeline.store import Store, open_store
from homegrasp.schemas.config import config_from_json
from homegrasp.schemas.config.check import DeepCheckConfig
from homegrasp.schemas.conventions import invert_transform, project
from homegrasp.schemas.outcomes import SEG_FIRST_OBJECT
from homegrasp.schemas.records import RootAttrs
from homegrasp.schemas.tolerances import DEPROJECTION_SLACK_M, PIXEL_SLACK_PX

from .label_consistency import (
    convex_pieces,
    deprojection_error,
    hull_signed_distance,
    instance_agreement,
    nearer_of_two,
    rasterize_depth,
    record_contacts,
    surface_distance,
    transform_points,
)

SCENES_STAGE = "scenes.simulate"
METRICS = ("coverage", "depth_share", "depth_median_mm", "contact_mm", "table_mm", "deprojection_mm", "hull_mm")


@dataclass
class DeepResult:
    """Outcome of a deep check: violations, what was looked at, per-object measurements."""

    violations: list[Violation] = field(default_factory=list)
    images: int = 0
    instances: int = 0
    grasps: int = 0
    per_object: dict[str, dict[str, list[float]]] = field(default_factory=lambda: defaultdict(lambda: defaultdict(list)))

    def add(self, path: str | Path, message: str, index=None) -> None:
        self.violations.append(Violation(str(path), index, message))

    def medians(self) -> dict[str, dict[str, float | int]]:
        """object id -> {"instances", "grasps", and the median of each of METRICS measured}."""
        out = {}
        for oid in sorted(self.per_object):
            m = self.per_object[oid]
            row: dict[str, float | int] = {"instances": len(m.get("coverage", [])), "grasps": len(m.get("contact_mm", []))}
            for name in METRICS:
                if m.get(name):
                    row[name] = float(np.median(m[name]))
            out[oid] = row
        return out

    def overall(self) -> dict[str, float]:
        """Median of each metric over every measurement (all objects)."""
        out = {}
        for name in METRICS:
            vals = [v for m in self.per_object.values() for v in m.get(name, [])]
            if vals:
                out[name] = float(np.median(vals))
        return out


class _Objects:
    """Lazily read visual meshes and grasp tables of the committed objects of a root."""

    def __init__(self, store: Store):
        self.store = store
        self._mesh: dict[str, object] = {}
        self._table: dict[str, object] = {}
        self._hulls: dict[str, list] = {}

    def mesh(self, oid: str):
        if oid not in self._mesh:
            self._mesh[oid] = read_visual_mesh(self.store.unit_dir("objects.prepare", oid))
        return self._mesh[oid]

    def hulls(self, oid: str):
        if oid not in self._hulls:
            self._hulls[oid] = convex_pieces(read_hulls(self.store.unit_dir("objects.prepare", oid)))
        return self._hulls[oid]

    def table(self, oid: str):
        if oid not in self._table:
            self._table[oid] = read_grasps(self.store.unit_dir("objects.grasps", oid))
        return self._table[oid]


def sample_images(store: Store, n: int, seed: int) -> list[tuple[str, int]]:
    """(unit key, image index) of ``n`` images drawn without replacement over every
    committed shard (all images when there are fewer), sorted."""
    pool = []
    for key in sorted(store.committed_keys(SCENES_STAGE)):
        n_img = int(open_shard(store.unit_url(SCENES_STAGE, key))["images/scene_index"].shape[0])
        pool += [(key, i) for i in range(n_img)]
    if len(pool) <= n:
        return pool
    pick = np.sort(np.random.default_rng(seed).choice(len(pool), size=n, replace=False))
    return [pool[int(k)] for k in pick]


def check_deep(root: str | Path, cfg: DeepCheckConfig = DeepCheckConfig()) -> DeepResult:
    """Run checks (a)-(c) on a sample of ``cfg.sample_images`` images of the dataset ``root``
    (a local directory or an object-store URL). Shards are read where they are, only the
    sampled images and their tables; the objects' meshes and grasp tables come through
    ``Store.unit_dir`` (on an object store: the host's bounded input cache, released after
    each shard), so the local disk in use does not grow with the root."""
    store = open_store(root)
    result = DeepResult()
    if not store.exists():
        result.add(str(root), "--deep needs a dataset root (it reads the objects' meshes and grasp tables)")
        return result
    try:
        attrs = RootAttrs.model_validate(dict(read_group(store.url).attrs))
        config = config_from_json(json.dumps(attrs.config))
    except Exception as exc:  # reported as a violation: the root cannot be read
        result.add(store.location("zarr.json"), f"no readable dataset configuration: {type(exc).__name__}: {exc}")
        return result
    render = config.scenes.render
    max_deproj = config.scenes.projection.max_deprojection_error_m
    objects = _Objects(store)
    by_shard: dict[str, list[int]] = defaultdict(list)
    for key, i in sample_images(store, cfg.sample_images, cfg.seed):
        by_shard[key].append(i)
    for key, images in by_shard.items():
        shard_path = store.unit_url(SCENES_STAGE, key)
        shard = open_shard(shard_path)
        sattrs = read_shard_attrs(shard)
        scene_objs = read_scene_objects(shard)
        offsets = read_grasp_offsets(shard)
        for i in images:
            img = read_image(shard, i)
            s = img["scene_index"]
            a, b = int(scene_objs["object_offsets"][s]), int(scene_objs["object_offsets"][s + 1])
            scene = _SceneView(ids=list(sattrs.scenes[s].object_ids), poses=scene_objs["object_pose"][a:b],
                               scales=scene_objs["object_scale"][a:b])
            grasps = read_grasps_of_image(shard, i, offsets)
            _check_image(result, f"{shard_path}", i, int(offsets[i]), img, scene, grasps, objects, cfg, render,
                         max_deproj)
            result.images += 1
        store.release_inputs()  # the objects' local copies may be evicted now (read into memory)
    return result


@dataclass(frozen=True)
class _SceneView:
    ids: list[str]
    poses: np.ndarray    # (n, 4, 4) T_world_object
    scales: np.ndarray   # (n,)


def _check_image(result: DeepResult, shard: str, i: int, first_row: int, img: dict, scene: _SceneView, grasps: dict,
                 objects: _Objects, cfg: DeepCheckConfig, render, max_deproj: float) -> None:
    seg, depth_clean, K = img["segmentation"], img["depth_clean"], img["intrinsics"]
    H, W = seg.shape
    T_cam_world = invert_transform(img["T_world_cam"])
    # (a) our own rasterisation of every instance of the scene
    own = []
    for j, oid in enumerate(scene.ids):
        mesh = objects.mesh(oid)
        v = transform_points(T_cam_world @ scene.poses[j], np.asarray(mesh.vertices) * scene.scales[j])
        own.append(rasterize_depth(v, mesh.faces, K, W, H, render.near_m, render.far_m))
    if own:
        stack = np.stack(own)
        nearest = np.argmin(stack, axis=0)
        for j, oid in enumerate(scene.ids):
            is_inst = seg == SEG_FIRST_OBJECT + j
            if int(is_inst.sum()) < cfg.min_visible_pixels:
                continue
            agr = instance_agreement(own[j], nearest == j, is_inst, depth_clean, cfg.depth_tolerance_m)
            result.instances += 1
            m = result.per_object[oid]
            m["coverage"].append(agr.coverage)
            m["depth_share"].append(agr.depth_share)
            m["depth_median_mm"].append(1e3 * agr.depth_median)
            if agr.coverage < cfg.min_coverage:
                result.add(f"{shard}/images/segmentation", f"instance {j} ({oid}): its visual mesh at the stored pose "
                           f"covers {agr.coverage:.1%} of its {agr.seg_pixels} pixels (< {cfg.min_coverage:.0%})", (i, j))
            if agr.depth_share < cfg.min_depth_share:
                result.add(f"{shard}/images/depth_clean", f"instance {j} ({oid}): rendered depth within "
                           f"{1e3 * cfg.depth_tolerance_m:g} mm of depth_clean on only {agr.depth_share:.1%} of "
                           f"{agr.depth_pixels} pixels (median |diff| {1e3 * agr.depth_median:.2f} mm)", (i, j))
    # (b) contacts on the surface and equal to the grasp-table row; (c) de-projection
    n = len(grasps["uv"])
    if n == 0:
        return
    result.grasps += n
    c_cam = record_contacts(grasps["tcp_cam"], grasps["quat_cam"], grasps["width"])
    c_world = transform_points(img["T_world_cam"], c_cam)
    inst = grasps["instance"].astype(np.int64)
    for j in np.unique(inst):
        rows = np.flatnonzero(inst == j)
        if j >= len(scene.ids):
            result.add(f"{shard}/grasps/instance", f"instance {j} not in the image's scene", first_row + int(rows[0]))
            continue
        oid, s, T = scene.ids[j], float(scene.scales[j]), scene.poses[j]
        p_obj = transform_points(invert_transform(T), c_world[rows]) / s          # (r, 2, 3) object frame, unscaled
        dist = s * surface_distance(objects.mesh(oid), p_obj.reshape(-1, 3)).reshape(-1, 2)
        table = objects.table(oid)
        gi = grasps["grasp_index"][rows].astype(np.int64)
        valid = gi < len(table.width)
        table_err = np.full(len(rows), np.inf)
        if valid.any():
            t_world = transform_points(T, np.asarray(table.contacts)[gi[valid]] * s)
            table_err[valid] = np.linalg.norm(t_world - c_world[rows][valid], axis=2).max(axis=1)
        m = result.per_object[oid]
        m["contact_mm"] += (1e3 * dist.max(axis=1)).tolist()
        m["hull_mm"] += (1e3 * s * hull_signed_distance(objects.hulls(oid), p_obj.reshape(-1, 3))).tolist()
        m["table_mm"] += (1e3 * table_err[valid]).tolist()
        for k in np.flatnonzero(dist.max(axis=1) > cfg.max_contact_distance_m):
            result.add(f"{shard}/grasps/tcp_cam", f"instance {j} ({oid}): contact {int(np.argmax(dist[k])) + 1} lies "
                       f"{1e3 * dist[k].max():.2f} mm from the surface at the stored pose", first_row + int(rows[k]))
        for k in np.flatnonzero(table_err > cfg.max_contact_distance_m):
            what = (f"{1e3 * table_err[k]:.2f} mm from grasp-table row {int(gi[k])} at the stored pose" if valid[k]
                    else f"grasp index {int(gi[k])} beyond the {len(table.width)} grasps of {oid}")
            result.add(f"{shard}/grasps/grasp_index", f"instance {j} ({oid}): contacts {what}", first_row + int(rows[k]))
    visible = nearer_of_two(c_cam)
    err = deprojection_error(grasps["uv"], visible, depth_clean, K)
    proj = project(visible, K)
    # The records store float32 poses: allow their rounding (~1e-4 px, ~1e-7 m) at the limits.
    off_pixel = np.abs(proj - grasps["uv"]).max(axis=1) > 0.5 + PIXEL_SLACK_PX
    for k in range(n):
        oid = scene.ids[inst[k]] if inst[k] < len(scene.ids) else "?"
        if np.isfinite(err[k]):
            result.per_object[oid]["deprojection_mm"].append(1e3 * float(err[k]))
        if off_pixel[k]:
            result.add(f"{shard}/grasps/uv", f"pixel {grasps['uv'][k].tolist()} is not the projection "
                       f"{np.round(proj[k], 2).tolist()} of the visible contact", first_row + k)
        elif not err[k] < max_deproj + DEPROJECTION_SLACK_M:
            result.add(f"{shard}/grasps/uv", f"visible contact de-projects from depth_clean with "
                       f"{1e3 * err[k]:.1f} mm error (>= {1e3 * max_deproj:g} mm)", first_row + k)
