"""``homegrasp check``: validate a dataset root or one shard against ``schemas/``.

Checks, each reported with its path and index:
- root: attributes (schema version, resolved config), done records parse;
- every done record: its unit directory exists and its digest matches the data;
- every Zarr output with a declared layout: arrays present, dtypes, shapes
  (symbolic sizes consistent), readable chunks, finite values, value ranges,
  unit quaternions with w >= 0, monotone offsets consistent with table lengths,
  valid enum codes, attributes validated by their pydantic model;
- shard invariants: pixels inside the image, scene/instance indices in range,
  outcome of the stored orientation consistent with ``success``, segmentation
  values known, object poses rigid, camera x-axis parallel to the floor, ids
  resolvable in the objects and furniture stages.

``--deep`` adds image–label consistency on a sample of images (``pipeline.check_deep``).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zarr
from pydantic import ValidationError

import schemas
from schemas.layout import ArraySpec, GroupSpec
from schemas.outcomes import SEG_FIRST_OBJECT, Outcome
from schemas.records import DoneRecord, RootAttrs

from .layout_doc import layout_specs
from .store import META, Store, digest_dir

# Where each stage's declared Zarr group sits inside a unit directory ("" = the unit itself).
GROUP_SUBPATH: dict[str, str] = {"objects.grasps": "grasps", "scenes.simulate": "", "dataset.balance": ""}


@dataclass
class Violation:
    path: str
    index: Any
    message: str


@dataclass
class CheckResult:
    violations: list[Violation] = field(default_factory=list)
    units: int = 0
    arrays: int = 0
    split_counts: dict[str, dict[str, int]] = field(default_factory=dict)
    stage_checks: bool = True

    def add(self, path: str, message: str, index: Any = None) -> None:
        self.violations.append(Violation(str(path), index, message))


def _first_bad(mask: np.ndarray) -> Any:
    idx = np.argwhere(mask)
    return tuple(int(i) for i in idx[0]) if idx.size else None


def _resolve_dim(sym: str, sizes: dict[str, int]) -> int | None:
    if sym.endswith("+1"):
        base = sizes.get(sym[:-2])
        return None if base is None else base + 1
    return sizes.get(sym)


def _model(dotted: str):
    mod, _, attr = dotted.rpartition(".")
    return getattr(importlib.import_module(mod), attr)


def validate_group(path: Path, spec: GroupSpec, result: CheckResult, sizes: dict[str, int] | None = None,
                   group: zarr.Group | None = None, _offsets: list | None = None) -> dict[str, np.ndarray]:
    """Validate a Zarr group against ``spec``; returns the arrays read (by "sub/name")."""
    top = _offsets is None
    offsets: list[tuple[str, ArraySpec, np.ndarray]] = [] if top else _offsets
    sizes = {} if sizes is None else sizes
    data: dict[str, np.ndarray] = {}
    if group is None:
        try:
            group = zarr.open_group(str(path), mode="r", zarr_format=3)
        except Exception as exc:  # noqa: BLE001
            result.add(path, f"not a readable Zarr v3 group: {type(exc).__name__}: {exc}")
            return data
    if spec.attrs_model:
        try:
            _model(spec.attrs_model).model_validate(dict(group.attrs))
        except ValidationError as exc:
            first = exc.errors()[0]
            result.add(f"{path}/zarr.json", f"attributes invalid at {'.'.join(map(str, first['loc']))}: {first['msg']}")
    for a in spec.arrays:
        apath = f"{path}/{a.name}"
        if a.name not in group:
            result.add(apath, "missing array")
            continue
        node = group[a.name]
        result.arrays += 1
        if str(node.dtype) != a.dtype:
            result.add(apath, f"dtype {node.dtype}, expected {a.dtype}")
            continue
        if node.ndim != len(a.shape):
            result.add(apath, f"shape {node.shape}, expected {a.shape}")
            continue
        bad_shape = False
        for dim, (want, got) in enumerate(zip(a.shape, node.shape)):
            if isinstance(want, int):
                if want != got:
                    result.add(apath, f"dimension {dim} is {got}, expected {want}")
                    bad_shape = True
            elif want.endswith("+1"):
                base = sizes.get(want[:-2])
                if base is None:
                    sizes[want[:-2]] = got - 1
                elif base + 1 != got:
                    result.add(apath, f"dimension {want} is {got}, expected {base + 1}")
                    bad_shape = True
            elif sizes.setdefault(want, got) != got:
                result.add(apath, f"dimension {want!r} is {got}, but {sizes[want]} elsewhere")
                bad_shape = True
        if bad_shape:
            continue
        try:
            values = np.asarray(node[...])
        except Exception as exc:  # noqa: BLE001 - truncated/corrupted chunk
            result.add(apath, f"unreadable data: {type(exc).__name__}: {exc}")
            continue
        data[a.name] = values
        _check_values(apath, a, values, result)
        if a.kind == "offsets":
            offsets.append((apath, a, values))
    for sub in spec.subgroups:
        spath = Path(f"{path}/{sub.name}")
        if sub.name not in group:
            if not sub.optional:
                result.add(spath, "missing group")
            continue
        sub_data = validate_group(spath, sub, result, sizes, group[sub.name], offsets)
        data.update({f"{sub.name}/{k}": v for k, v in sub_data.items()})
    if not top:
        return data
    # Offsets last: the tables they index may live in sibling groups.
    for apath, a, values in offsets:
        if values.size == 0 or values[0] != 0:
            result.add(apath, "offsets must start at 0", 0)
        elif np.any(np.diff(values) < 0):
            result.add(apath, "offsets not monotone", _first_bad(np.diff(values) < 0))
        rows = sizes.get(a.offsets_of or "")
        if values.size and rows is not None and values[-1] != rows:
            result.add(apath, f"last offset {int(values[-1])} != table length {rows} ({a.offsets_of})", values.size - 1)
    return data


def _check_values(apath: str, a: ArraySpec, v: np.ndarray, result: CheckResult) -> None:
    if v.size == 0:
        return
    if v.dtype.kind == "f" and not a.allow_nan:
        bad = ~np.isfinite(v)
        if bad.any():
            result.add(apath, "NaN or inf", _first_bad(bad))
            return
    if a.min is not None and (v < a.min).any():
        result.add(apath, f"value below {a.min}", _first_bad(v < a.min))
    if a.max is not None and (v > a.max).any():
        result.add(apath, f"value above {a.max}", _first_bad(v > a.max))
    if a.kind == "unit_quaternion":
        norm = np.linalg.norm(v.astype(np.float64), axis=-1)
        if (np.abs(norm - 1.0) > 1e-3).any():
            result.add(apath, "quaternion not unit norm", _first_bad(np.abs(norm - 1.0) > 1e-3))
        if (v[..., 0] < 0).any():
            result.add(apath, "quaternion with w < 0", _first_bad(v[..., 0] < 0))
    if a.kind == "enum":
        bad = ~np.isin(v, np.asarray(a.enum_values))
        if bad.any():
            result.add(apath, f"invalid code {v[tuple(np.argwhere(bad)[0])]}", _first_bad(bad))


class _Ids:
    """Lazily resolves object and furniture ids against committed units of a root."""

    def __init__(self, store: Store | None):
        self.store = store
        self._keys: dict[str, set[str]] = {}
        self._grasp_counts: dict[str, int] = {}

    def _committed(self, stage: str) -> set[str] | None:
        if self.store is None:
            return None
        if stage not in self._keys:
            self._keys[stage] = set(self.store.committed_keys(stage))
        return self._keys[stage]

    def objects(self) -> set[str] | None:
        return self._committed("objects.prepare")

    def furniture(self) -> set[str] | None:
        return self._committed("furniture.annotate")

    def grasp_count(self, object_id: str) -> int | None:
        if self.store is None:
            return None
        if object_id not in self._grasp_counts:
            try:
                g = zarr.open_group(str(self.store.unit_dir("objects.grasps", object_id) / "grasps"), mode="r")
                self._grasp_counts[object_id] = int(g["width"].shape[0])
            except Exception:  # noqa: BLE001 - reported elsewhere
                self._grasp_counts[object_id] = -1
        n = self._grasp_counts[object_id]
        return None if n < 0 else n


def check_shard(path: Path, result: CheckResult, ids: _Ids) -> None:
    """Layout + invariants of one scene shard."""
    from schemas.shard import SHARD_LAYOUT, ShardAttrs

    d = validate_group(path, SHARD_LAYOUT, result)
    try:
        attrs = ShardAttrs.model_validate(dict(zarr.open_group(str(path), mode="r").attrs))
    except Exception:  # noqa: BLE001 - already reported by validate_group
        return
    need = ["scenes/object_offsets", "images/scene_index", "images/grasp_offsets", "grasps/uv", "grasps/instance",
            "grasps/success", "grasps/outcomes", "grasps/orientation_index", "images/T_world_cam",
            "images/segmentation"]
    if any(k not in d for k in need):
        return
    n_scenes = len(attrs.scenes)
    obj_off = d["scenes/object_offsets"]
    if obj_off.size != n_scenes + 1:
        result.add(f"{path}/scenes/object_offsets", f"{obj_off.size - 1} scenes, attributes list {n_scenes}")
        return
    counts = np.diff(obj_off)
    for s, rec in enumerate(attrs.scenes):
        if len(rec.object_ids) != counts[s]:
            result.add(f"{path}/zarr.json", f"scene {rec.scene_id}: {len(rec.object_ids)} object ids, "
                       f"{counts[s]} poses", s)
        known = ids.objects()
        if known is not None:
            for i, oid in enumerate(rec.object_ids):
                if oid not in known:
                    result.add(f"{path}/zarr.json", f"scene {rec.scene_id}: dangling object id {oid!r}", (s, i))
        fknown = ids.furniture()
        if fknown is not None and rec.furniture_id not in fknown:
            result.add(f"{path}/zarr.json", f"scene {rec.scene_id}: dangling furniture id {rec.furniture_id!r}", s)
    scene_index = d["images/scene_index"]
    if (scene_index >= n_scenes).any():
        result.add(f"{path}/images/scene_index", f"scene index >= {n_scenes}", _first_bad(scene_index >= n_scenes))
        return
    H, W = attrs.image_height, attrs.image_width
    uv = d["grasps/uv"]
    outside = (uv[:, 0] >= W) | (uv[:, 1] >= H) | (uv < 0).any(axis=1)
    if outside.any():
        result.add(f"{path}/grasps/uv", f"pixel outside the {W}x{H} image", _first_bad(outside))
    g_off = d["images/grasp_offsets"]
    if g_off.size == scene_index.size + 1 and g_off[-1] == uv.shape[0] and np.all(np.diff(g_off) >= 0):
        image_of_grasp = np.repeat(np.arange(scene_index.size), np.diff(g_off))
        n_obj = counts[scene_index[image_of_grasp]]
        inst = d["grasps/instance"]
        bad = inst >= n_obj
        if bad.any():
            result.add(f"{path}/grasps/instance", "instance index beyond the scene's objects", _first_bad(bad))
        oi = d["grasps/orientation_index"].astype(np.int64)
        outc = d["grasps/outcomes"]
        if outc.size and (oi < outc.shape[1]).all():
            stored = outc[np.arange(outc.shape[0]), oi]
            bad = (stored == Outcome.SUCCESS) != d["grasps/success"]
            if bad.any():
                result.add(f"{path}/grasps/success", "success flag disagrees with the stored orientation's outcome",
                           _first_bad(bad))
        gi = d.get("grasps/grasp_index")
        if gi is not None and ids.store is not None and inst.size and not bad.any():
            # Grasp counts per instance row of the shard, then one vectorised comparison.
            oids = [oid for rec in attrs.scenes for oid in rec.object_ids]
            counts_of = [ids.grasp_count(o) for o in oids]
            limit = np.array([np.iinfo(np.int64).max if c is None else c for c in counts_of] or [0], dtype=np.int64)
            row = obj_off[scene_index[image_of_grasp]] + inst
            over = gi >= limit[row]
            if over.any():
                k = int(np.flatnonzero(over)[0])
                result.add(f"{path}/grasps/grasp_index", f"grasp index {int(gi[k])} beyond the {int(limit[row[k]])} "
                           f"grasps of {oids[int(row[k])]}", k)
    seg = d["images/segmentation"]
    if seg.size:
        max_seg = seg.reshape(seg.shape[0], -1).max(axis=1)
        bad = max_seg >= SEG_FIRST_OBJECT + counts[scene_index]
        if bad.any():
            result.add(f"{path}/images/segmentation", "segment value of no object in the scene", _first_bad(bad))
    P = d.get("scenes/object_pose")
    if P is not None and P.size:
        not_rigid = (np.abs(np.einsum("nij,nkj->nik", P[:, :3, :3], P[:, :3, :3]) - np.eye(3)).max(axis=(1, 2)) > 1e-6) \
            | (np.linalg.det(P[:, :3, :3]) < 0) | (np.abs(P[:, 3] - [0.0, 0.0, 0.0, 1.0]).max(axis=1) > 0)
        if not_rigid.any():
            result.add(f"{path}/scenes/object_pose", "object pose is not a rigid transform", _first_bad(not_rigid))
    T = d["images/T_world_cam"]
    if T.size:
        R = T[:, :3, :3]
        ortho = np.abs(np.einsum("nij,nkj->nik", R, R) - np.eye(3)).max(axis=(1, 2)) > 1e-6
        if ortho.any():
            result.add(f"{path}/images/T_world_cam", "rotation not orthonormal", _first_bad(ortho))
        tilted = np.abs(R[:, 2, 0]) > 1e-6
        if tilted.any():
            result.add(f"{path}/images/T_world_cam", "camera x-axis not parallel to the floor", _first_bad(tilted))
    split = attrs.scenes[0].split if attrs.scenes else "?"
    c = result.split_counts.setdefault(split, {"scenes": 0, "images": 0, "grasps": 0, "positives": 0})
    c["scenes"] += n_scenes
    c["images"] += int(scene_index.size)
    c["grasps"] += int(uv.shape[0])
    c["positives"] += int(d["grasps/success"].sum())


def check_path(path: str | Path, stage_checks: bool = True) -> CheckResult:
    """Check a root, one committed unit, or a standalone shard. ``stage_checks`` runs the
    stages' own ``check_unit`` hooks too."""
    path = Path(path)
    result = CheckResult(stage_checks=stage_checks)
    if (path / META).is_dir():
        check_root(path, result)
    elif (path / "zarr.json").is_file() and (path.parent.parent / META).is_dir():
        store = Store(path.parent.parent)
        stage, key = path.parent.name, path.name
        _check_unit(store, stage, key, result, _Ids(store))
    elif (path / "zarr.json").is_file():
        check_shard(path, result, _Ids(None))
        result.units += 1
    else:
        result.add(path, "neither a homegrasp dataset root nor a shard")
    return result


def _check_unit(store: Store, stage: str, key: str, result: CheckResult, ids: _Ids) -> None:
    result.units += 1
    udir = store.unit_dir(stage, key)
    dpath = store.done_path(stage, key)
    try:
        rec = DoneRecord.model_validate_json(dpath.read_text())
    except FileNotFoundError:
        result.add(dpath, "unit has no done record")
        return
    except ValueError as exc:
        result.add(dpath, f"done record invalid: {str(exc).splitlines()[0]}")
        return
    if not udir.is_dir():
        result.add(udir, "done record without unit directory")
        return
    actual = digest_dir(udir)
    if actual != rec.digest:
        result.add(udir, f"digest mismatch: record {rec.digest[:16]}…, data {actual[:16]}…")
    specs = dict(layout_specs())
    if stage == "scenes.simulate":
        check_shard(udir, result, ids)
    elif stage in specs:
        validate_group(udir / GROUP_SUBPATH.get(stage, ""), specs[stage], result)
    from stages import registry

    if not result.stage_checks:
        return
    try:
        st = registry().get(stage)
    except ImportError as exc:
        result.add(udir, f"stage {stage} cannot be loaded: {exc}")
        return
    if st is not None and st.check_unit is not None:
        for p, index, message in st.check_unit(udir, ids):
            result.add(p, message, index)


def check_root(root: Path, result: CheckResult) -> None:
    store = Store(root)
    try:
        attrs = RootAttrs.model_validate(dict(zarr.open_group(str(root), mode="r", zarr_format=3).attrs))
        if attrs.schema_version.split(".")[0] != schemas.SCHEMA_VERSION.split(".")[0]:
            result.add(root / "zarr.json", f"schema version {attrs.schema_version}, this checker reads "
                       f"{schemas.SCHEMA_VERSION}")
    except Exception as exc:  # noqa: BLE001
        result.add(root / "zarr.json", f"root attributes invalid: {type(exc).__name__}: {str(exc).splitlines()[0]}")
    ids = _Ids(store)
    done_root = store.meta / "done"
    for stage_dir in sorted(done_root.iterdir()) if done_root.is_dir() else []:
        for rec_path in sorted(stage_dir.glob("*.json")):
            _check_unit(store, stage_dir.name, rec_path.stem, result, ids)
