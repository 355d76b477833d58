"""``homegrasp check``: validate a dataset root, one committed unit or a standalone unit group.

Generic checks, each violation reported once with its path and index:
- root: attributes (schema version, resolved config), done records parse, every done
  record names a registered stage (a misspelt or unknown stage is a violation);
- every done record: its unit directory exists and its digest matches the data;
- every Zarr group a stage declares (``Stage.layouts``): arrays present, dtypes, shapes
  (symbolic sizes consistent), readable chunks, finite values, value ranges, unit
  quaternions with w >= 0, monotone offsets consistent with table lengths, valid enum
  codes, attributes validated by their pydantic model.

A root is read unit by unit through ``Store.unit_copies``: in place on a local root; on an
object-store root in batches of local copies (about ``CHECK_WINDOW_BYTES``) that are
removed once checked, so the checker's local disk does not grow with the root. There, the
units of a stage that declares no layout and no check (whose only check is their digest) are
compared with the bucket listing instead: every object of the record's attempt present with
the size and ETag recorded at commit (``check_root``; ``read_all`` downloads them too).

Invariants the layout cannot express are the stages' own ``Stage.checks`` (e.g. the
scene shard's in ``homegrasp.stages.scenes.shard_check``), each tested in one place. The
checker knows no stage by name: it is handed the ``StageRegistry``.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import zarr
from pydantic import ValidationError

from homegrasp import schemas
from homegrasp.schemas.layout import ArraySpec, GroupSpec, done_relpath
from homegrasp.schemas.records import DoneRecord, RootAttrs
from homegrasp.schemas.tolerances import QUATERNION_NORM_ATOL

from .stage import Stage, StageRegistry
from .store import META, LocalStore, ObjectStore, Store, UnitCopy, UnitCorrupt, is_url, verify_digest

CHECK_WINDOW_BYTES = 64 * 2**20  # local copies of an object-store root's units held at once by ``check``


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
    peak_local_bytes: int = 0  # the most bytes of local unit copies held at once (object-store root)
    listed_units: int = 0  # object-store root: units compared with the bucket listing, not downloaded

    def add(self, path: str | Path, message: str, index: Any = None) -> None:
        self.violations.append(Violation(str(path), index, message))


def first_bad(mask: np.ndarray) -> Any:
    idx = np.argwhere(mask)
    return tuple(int(i) for i in idx[0]) if idx.size else None


def _model(dotted: str):
    mod, _, attr = dotted.rpartition(".")
    return getattr(importlib.import_module(mod), attr)


def _member(group: zarr.Group, name: str, path: str, result: CheckResult, optional: bool = False,
            kind: str = "array"):
    """``group[name]``, or None after reporting it missing or unreadable (a corrupt ``zarr.json``
    of a member is a violation at its path, not a crash of the checker)."""
    try:
        return group[name]
    except KeyError:
        if not optional:
            result.add(path, f"missing {kind}")
    except Exception as exc:  # zarr raises JSON/metadata errors of many types
        result.add(f"{path}/zarr.json", f"unreadable {kind} metadata: {type(exc).__name__}: {exc}")
    return None


def validate_group(path: Path, spec: GroupSpec, result: CheckResult, sizes: dict[str, int] | None = None,
                   group: zarr.Group | None = None,
                   _offsets: list[tuple[str, ArraySpec, np.ndarray]] | None = None) -> dict[str, np.ndarray]:
    """Validate a Zarr group against ``spec``; returns the arrays read (by "sub/name")."""
    top = _offsets is None
    offsets: list[tuple[str, ArraySpec, np.ndarray]] = [] if _offsets is None else _offsets
    sizes = {} if sizes is None else sizes
    data: dict[str, np.ndarray] = {}
    if group is None:
        try:
            group = zarr.open_group(str(path), mode="r", zarr_format=3)
        except Exception as exc:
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
        node = _member(group, a.name, apath, result)
        if node is None:
            continue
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
        except Exception as exc:  # truncated/corrupted chunk
            result.add(apath, f"unreadable data: {type(exc).__name__}: {exc}")
            continue
        data[a.name] = values
        _check_values(apath, a, values, result)
        if a.kind == "offsets":
            offsets.append((apath, a, values))
    for sub in spec.subgroups:
        spath = Path(f"{path}/{sub.name}")
        node = _member(group, sub.name, str(spath), result, optional=sub.optional, kind="group")
        if node is None:
            continue
        sub_data = validate_group(spath, sub, result, sizes, node, offsets)
        data.update({f"{sub.name}/{k}": v for k, v in sub_data.items()})
    if not top:
        return data
    # Offsets last: the tables they index may live in sibling groups.
    for apath, a, values in offsets:
        if values.size == 0 or values[0] != 0:
            result.add(apath, "offsets must start at 0", 0)
        elif np.any(np.diff(values) < 0):
            result.add(apath, "offsets not monotone", first_bad(np.diff(values) < 0))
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
            result.add(apath, "NaN or inf", first_bad(bad))
            return
    if a.min is not None and (v < a.min).any():
        result.add(apath, f"value below {a.min}", first_bad(v < a.min))
    if a.max is not None and (v > a.max).any():
        result.add(apath, f"value above {a.max}", first_bad(v > a.max))
    if a.kind == "unit_quaternion":
        norm = np.linalg.norm(v.astype(np.float64), axis=-1)
        if (np.abs(norm - 1.0) > QUATERNION_NORM_ATOL).any():
            result.add(apath, "quaternion not unit norm", first_bad(np.abs(norm - 1.0) > QUATERNION_NORM_ATOL))
        if (v[..., 0] < 0).any():
            result.add(apath, "quaternion with w < 0", first_bad(v[..., 0] < 0))
    if a.kind == "enum":
        bad = ~np.isin(v, np.asarray(a.enum_values))
        if bad.any():
            result.add(apath, f"invalid code {v[tuple(np.argwhere(bad)[0])]}", first_bad(bad))


class CheckContext:
    """What a stage's unit check may consult besides its unit: the committed unit keys of
    other stages (``committed(stage)``, None when checking a unit outside a root), a
    ``memo`` dict shared by all units of one check run, and ``count`` for the statistics
    of ``homegrasp check --stats``."""

    def __init__(self, store: Store | None, result: CheckResult):
        self.store = store
        self.memo: dict[Any, Any] = {}
        self._result = result
        self._keys: dict[str, set[str]] = {}

    def committed(self, stage: str) -> set[str] | None:
        if self.store is None:
            return None
        if stage not in self._keys:
            self._keys[stage] = set(self.store.committed_keys(stage))
        return self._keys[stage]

    def count(self, split: str, name: str, n: int) -> None:
        c = self._result.split_counts.setdefault(split, {})
        c[name] = c.get(name, 0) + int(n)


def check_path(path: str | Path, registry: StageRegistry, stage_checks: bool = True,
               window_bytes: int = CHECK_WINDOW_BYTES, read_all: bool = False) -> CheckResult:
    """Check a root, one committed unit, or a standalone unit group (a shard, a selection)
    against the stages of ``registry``. ``stage_checks=False`` skips the stages' own
    invariant checks (layouts and digests only); an object-store root is streamed in
    batches of about ``window_bytes`` of local copies (``check_root``), and ``read_all``
    downloads the units that the bucket listing would otherwise verify."""
    result = CheckResult(stage_checks=stage_checks)
    if is_url(path):
        remote = ObjectStore(str(path))
        if not remote.exists():
            result.add(str(path), "not a homegrasp dataset root (no root group, no done records)")
        else:
            check_root(remote, registry, result, window_bytes, read_all)
        return result
    path = Path(path)
    if (path / META).is_dir():
        check_root(LocalStore(path), registry, result)
    elif (path / "zarr.json").is_file() and (path.parent.parent / META).is_dir():
        store = LocalStore(path.parent.parent)
        stage, key = path.parent.name, path.name
        for unit in store.unit_copies(stage, [key]):
            _check_unit(store, registry, stage, unit, result, CheckContext(store, result))
    elif (path / "zarr.json").is_file():
        _check_standalone(path, registry, result)
    else:
        result.add(path, "neither a homegrasp dataset root nor a unit group")
    return result


def _check_standalone(path: Path, registry: StageRegistry, result: CheckResult) -> None:
    """A unit group outside a root: the stage whose top-level layout's attributes model
    validates the group's attributes."""
    result.units += 1
    try:
        attrs = dict(zarr.open_group(str(path), mode="r", zarr_format=3).attrs)
    except Exception as exc:
        result.add(path, f"not a readable Zarr v3 group: {type(exc).__name__}: {exc}")
        return
    matches = []
    for st in registry.values():
        for lay in st.layouts:
            if lay.subpath == "" and lay.spec.attrs_model:
                try:
                    _model(lay.spec.attrs_model).model_validate(attrs)
                except ValidationError:
                    continue
                matches.append(st)
    if len(matches) != 1:
        result.add(path / "zarr.json", "attributes match no registered stage's layout" if not matches else
                   f"attributes match the layouts of {', '.join(st.name for st in matches)}")
        return
    _check_layouts_and_invariants(path, matches[0], result, CheckContext(None, result))


def _check_layouts_and_invariants(udir: Path, st: Stage, result: CheckResult, ctx: CheckContext) -> None:
    data: dict[str, np.ndarray] = {}
    for lay in st.layouts:
        read = validate_group(udir / lay.subpath if lay.subpath else udir, lay.spec, result)
        data.update({f"{lay.subpath}/{k}" if lay.subpath else k: v for k, v in read.items()})
    if not result.stage_checks:
        return
    for check in st.checks:
        for p, index, message in check(udir, data, ctx):
            result.add(p if p and (Path(p).is_absolute() or is_url(p)) else (udir / p if p else udir), message, index)


def _check_unit(store: Store, registry: StageRegistry, stage: str, unit: UnitCopy, result: CheckResult,
                ctx: CheckContext) -> None:
    """One committed unit as ``Store.unit_copies`` handed it out (violation paths inside its
    local copy are shown under the unit's own location)."""
    result.units += 1
    result.peak_local_bytes = max(result.peak_local_bytes, unit.local_bytes)
    st = registry.get(stage)
    if st is None:
        result.add(store.location(done_relpath(stage, unit.key)),
                   f"unit of unknown stage {stage!r} (registered: {', '.join(registry)})")
        return
    rec = None
    if unit.record_text is not None:
        try:
            rec = DoneRecord.model_validate_json(unit.record_text)
        except ValueError as exc:
            result.add(store.location(done_relpath(stage, unit.key)), f"done record invalid: {str(exc).splitlines()[0]}")
            return
    elif not unit.record_indexed:  # an indexed record parsed when the index was built (same ETag)
        result.add(store.location(done_relpath(stage, unit.key)), "unit has no done record")
        return
    if unit.error is not None:
        result.add(unit.error.path, unit.error.reason)
        return
    for err in unit.object_errors:
        result.add(err.path, err.reason)
    if unit.listed:  # compared with the record's commit-time objects in the bucket listing
        result.listed_units += 1
        return
    shown = unit.url or store.unit_url(stage, unit.key, rec)
    if unit.path is None:  # unit_copies hands out existing directories only
        result.add(shown, "done record without unit directory")
        return
    first = len(result.violations)
    if not unit.verified and rec is not None:
        try:
            verify_digest(unit.path, rec.digest, shown)
        except UnitCorrupt as exc:
            result.add(exc.path, exc.reason)
    _check_layouts_and_invariants(unit.path, st, result, ctx)
    result.violations[first:] = [relocate(v, unit.path, shown) for v in result.violations[first:]]


def relocate(v: Violation, local: str | Path, shown: str | Path) -> Violation:
    """``v`` with a path under the local copy ``local`` shown under ``shown`` (a URL)."""
    local, shown = str(local), str(shown)
    if str(local) == str(shown) or not v.path.startswith(local):
        return v
    return replace(v, path=shown + v.path[len(local):])


def check_root(store: Store, registry: StageRegistry, result: CheckResult,
               window_bytes: int = CHECK_WINDOW_BYTES, read_all: bool = False) -> None:
    """Every committed unit of a root, streamed unit by unit (``Store.unit_copies``): an
    object-store root never holds more than about ``window_bytes`` of local copies (or one
    unit larger than that; ``result.peak_local_bytes``), and the input copies stage checks
    read are released after each unit.

    What is read of a unit is what its checks need: the units of a stage with layouts (or,
    with ``stage_checks``, stage checks) are read whole, as on a local root. Those of a stage
    with neither need only their digest verified: on a local root by reading them; on an
    object-store root by comparing the bucket's listing with the sizes and ETags the done
    record holds from the commit (``read_data=False``; an ETag names the stored content, so
    any rewrite, truncation, removal or added object is found without a download), unless
    ``read_all`` (``check --deep``) asks for every unit's bytes."""
    try:
        attrs = RootAttrs.model_validate(dict(zarr.open_group(store.url, mode="r", zarr_format=3).attrs))
        if attrs.schema_version.split(".")[0] != schemas.SCHEMA_VERSION.split(".")[0]:
            result.add(store.location("zarr.json"), f"schema version {attrs.schema_version}, this checker reads "
                       f"{schemas.SCHEMA_VERSION}")
    except Exception as exc:
        result.add(store.location("zarr.json"),
                   f"root attributes invalid: {type(exc).__name__}: {str(exc).splitlines()[0]}")
    ctx = CheckContext(store, result)
    for stage in store.done_stages():
        st = registry.get(stage)
        read_data = read_all or (st is not None and bool(st.layouts or (result.stage_checks and st.checks)))
        for unit in store.unit_copies(stage, None, window_bytes, read_data=read_data):  # one listing of the records
            try:
                _check_unit(store, registry, stage, unit, result, ctx)
            finally:
                store.release_inputs()
