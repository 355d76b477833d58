"""Write and read Zarr v3 groups described by a ``schemas.layout.GroupSpec``.

One writer call creates a whole group (never appends), so a unit's output is
complete or absent. Image stacks (3-D arrays whose first dimension counts images)
get one image per chunk and zarr-3 shards of ``images_per_shard`` images, which
keeps random access per image cheap while writing few files. Everything else is
stored as a single chunk: ragged tables are read whole column by column (zarr has
~2 ms overhead per call, PLATFORM_NOTES).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import zarr
from zarr.codecs import ZstdCodec

from homegrasp.schemas.layout import ArraySpec, GroupSpec


class LayoutError(ValueError):
    """Arrays handed to a writer do not match the declared layout."""


def _flatten(spec: GroupSpec, prefix: str = "") -> list[tuple[str, ArraySpec, GroupSpec]]:
    out = [(f"{prefix}{a.name}", a, spec) for a in spec.arrays]
    for sub in spec.subgroups:
        out.extend(_flatten(sub, f"{prefix}{sub.name}/"))
    return out


def _coerce(path: str, spec: ArraySpec, value: Any, sizes: dict[str, int]) -> np.ndarray:
    arr = np.asarray(value)
    target = np.dtype(spec.dtype)
    if arr.size and arr.dtype != target:
        same_kind = np.can_cast(arr.dtype, target, casting="same_kind") or (
            arr.dtype.kind in "iub" and target.kind in "iub")
        if not same_kind:
            raise LayoutError(f"{path}: dtype {arr.dtype} cannot become {target}")
    arr = np.ascontiguousarray(arr, dtype=target)
    if arr.ndim != len(spec.shape):
        raise LayoutError(f"{path}: expected {len(spec.shape)} dimensions {spec.shape}, got shape {arr.shape}")
    for dim, (want, got) in enumerate(zip(spec.shape, arr.shape)):
        if isinstance(want, int):
            if want != got:
                raise LayoutError(f"{path}: dimension {dim} must be {want}, got {got}")
        elif sizes.setdefault(want, got) != got:
            raise LayoutError(f"{path}: dimension {want!r} is {sizes[want]} elsewhere, got {got}")
    if not spec.allow_nan and arr.dtype.kind == "f" and arr.size and not np.isfinite(arr).all():
        raise LayoutError(f"{path}: contains NaN or inf")
    return arr


def is_image_stack(spec: ArraySpec) -> bool:
    return len(spec.shape) == 3 and spec.shape[0] == "n_images"


def write_group(path: str | Path, spec: GroupSpec, arrays: dict[str, Any], attrs: dict | None = None,
                zstd_level: int = 3, images_per_shard: int = 16) -> None:
    """Create the group ``path`` (absent or an empty directory) holding ``arrays`` laid out as ``spec``.

    ``arrays`` maps "sub/array" paths relative to the group to array-likes. Every
    non-optional array of the spec must be present and no other may be.
    """
    path = Path(path)
    entries = _flatten(spec)
    known = {p for p, _, _ in entries}
    unknown = sorted(set(arrays) - known)
    if unknown:
        raise LayoutError(f"arrays not in layout {spec.name!r}: {unknown}")
    sizes: dict[str, int] = {}
    coerced: dict[str, np.ndarray] = {}
    for p, a, g in entries:
        if p not in arrays:
            if g.optional:
                continue
            raise LayoutError(f"missing array {p!r} of layout {spec.name!r}")
        coerced[p] = _coerce(p, a, arrays[p], sizes)
    if path.exists() and (not path.is_dir() or any(path.iterdir())):
        raise FileExistsError(f"refusing to overwrite existing {path}")
    root = zarr.open_group(str(path), mode="w-", zarr_format=3)
    if attrs:
        root.attrs.update(attrs)
    compressors = ZstdCodec(level=zstd_level)
    groups: dict[str, zarr.Group] = {"": root}
    for p, a, _ in entries:
        if p not in coerced:
            continue
        parent, _, name = p.rpartition("/")
        if parent not in groups:
            node = root
            for part in parent.split("/"):
                node = node.require_group(part)
            groups[parent] = node
        data = coerced[p]
        if is_image_stack(a):
            n, h, w = data.shape
            chunks = (1, max(h, 1), max(w, 1))
            shards = (max(1, min(images_per_shard, n)), max(h, 1), max(w, 1))
        else:
            chunks = tuple(max(s, 1) for s in data.shape)
            shards = None
        arr = groups[parent].create_array(name, shape=data.shape, dtype=data.dtype, chunks=chunks, shards=shards,
                                          compressors=compressors, fill_value=0,
                                          attributes={"unit": a.unit, "frame": a.frame})
        if data.size:
            arr[...] = data


def read_group(path: str | Path) -> zarr.Group:
    """Open a group read-only (local path or any fsspec URL zarr supports)."""
    return zarr.open_group(str(path), mode="r", zarr_format=3)


def read_arrays(group: zarr.Group, names: list[str]) -> dict[str, np.ndarray]:
    """Whole columns ``names`` ("sub/array" paths) as numpy arrays."""
    return {n: np.asarray(group[n][...]) for n in names}
