"""Write and read Zarr v3 groups described by a ``schemas.layout.GroupSpec``.

One writer creates a whole group (a unit's output directory is complete when the
unit commits, or absent). Image stacks (3-D arrays whose first dimension counts
images) get one image per chunk and zarr-3 shards of ``images_per_shard`` images,
which keeps random access per image cheap while writing few files; ``GroupWriter``
streams them image by image, writing each shard whole once its images are there. Everything else is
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
    # All finite iff the smallest and the largest value are (min and max propagate NaN): two
    # reductions instead of a bool array per image.
    if not spec.allow_nan and arr.dtype.kind == "f" and arr.size and not (np.isfinite(arr.min())
                                                                         and np.isfinite(arr.max())):
        raise LayoutError(f"{path}: contains NaN or inf")
    return arr


def _all_images_nonzero(block: np.ndarray) -> bool:
    """Does every image of the (n, H, W) ``block`` have a bit set (is none all zero bytes, the
    fill value zarr leaves out; -0.0 has a bit set)?"""
    flat = block.reshape(len(block), -1)
    size = flat.dtype.itemsize
    bits = flat.view(f"u{size}") if size in (1, 2, 4, 8) else flat.view(np.uint8)
    return bool(bits.any(axis=1).all())


def is_image_stack(spec: ArraySpec) -> bool:
    return len(spec.shape) == 3 and spec.shape[0] == "n_images"


def write_group(path: str | Path, spec: GroupSpec, arrays: dict[str, Any], attrs: dict | None = None,
                zstd_level: int = 3, images_per_shard: int = 16) -> None:
    """Create the group ``path`` (absent or an empty directory) holding ``arrays`` laid out as ``spec``.

    ``arrays`` maps "sub/array" paths relative to the group to array-likes. Every
    non-optional array of the spec must be present and no other may be. Nothing is
    written when they do not match the layout (``LayoutError``).
    """
    GroupWriter(path, spec, zstd_level, images_per_shard).close(arrays, attrs)


class GroupWriter:
    """Writes the group ``path`` laid out as ``spec`` in steps, so that image stacks never
    have to be held whole: ``add_image`` appends one image to a stack, and every
    ``images_per_shard`` images of a stack are written as one whole zarr shard at once (no
    read-modify-write); ``close`` writes the stacks' last images and every other array and
    the attributes. ``image`` reads an added image back. The files are byte-identical to
    a ``write_group`` of the same arrays (``write_group`` is this writer with every array
    handed to ``close``). The group is created with its first shard, or at ``close``.
    """

    def __init__(self, path: str | Path, spec: GroupSpec, zstd_level: int = 3, images_per_shard: int = 16):
        self.path = Path(path)
        self.spec = spec
        self.images_per_shard = images_per_shard
        self._compressors = ZstdCodec(level=zstd_level)
        self._entries = _flatten(spec)
        self._stacks = {p: a for p, a, _ in self._entries if is_image_stack(a)}
        self._sizes: dict[str, int] = {}       # named dimensions seen so far (not n_images)
        self._pending: dict[str, list[np.ndarray]] = {p: [] for p in self._stacks}
        self._written: dict[str, int] = {p: 0 for p in self._stacks}
        self._arrays: dict[str, zarr.Array] = {}
        self._groups: dict[str, zarr.Group] = {}

    def count(self, path: str) -> int:
        """Images added to stack ``path`` so far (the index the next one gets)."""
        return self._written[path] + len(self._pending[path])

    def add_image(self, path: str, image: Any) -> int:
        """Append one (H, W) image to the image stack ``path`` ("images/depth_clean"); returns
        its index. The image is validated (dtype, size, finiteness) and kept by reference
        until its shard is written: do not modify it afterwards."""
        if path not in self._stacks:
            raise LayoutError(f"{path!r} is not an image stack of layout {self.spec.name!r}")
        spec = self._stacks[path]
        sizes = {k: v for k, v in self._sizes.items() if k != spec.shape[0]}
        one = _coerce(path, spec, np.asarray(image)[None], sizes)
        sizes.pop(str(spec.shape[0]), None)
        self._sizes.update(sizes)
        self._pending[path].append(one[0])
        if len(self._pending[path]) == self.images_per_shard:
            self._flush(path, total=None)
        return self.count(path) - 1

    def image(self, path: str, i: int) -> np.ndarray:
        """Image ``i`` of stack ``path``, as added (read back from its written shard)."""
        if not 0 <= i < self.count(path):
            raise IndexError(f"{path}: image {i} of {self.count(path)}")
        if i >= self._written[path]:
            return self._pending[path][i - self._written[path]]
        return np.asarray(self._arrays[path][i])

    def _group(self, parent: str) -> zarr.Group:
        if "" not in self._groups:
            if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
                raise FileExistsError(f"refusing to overwrite existing {self.path}")
            self._groups[""] = zarr.open_group(str(self.path), mode="w-", zarr_format=3)
        if parent not in self._groups:
            node = self._groups[""]
            for part in parent.split("/"):
                node = node.require_group(part)
            self._groups[parent] = node
        return self._groups[parent]

    def _create(self, path: str, spec: ArraySpec, shape: tuple[int, ...], dtype: np.dtype,
                n_images: int | None = None) -> zarr.Array:
        parent, _, name = path.rpartition("/")
        if is_image_stack(spec):
            n, h, w = shape if n_images is None else (n_images, *shape[1:])
            chunks: tuple[int, ...] = (1, max(h, 1), max(w, 1))
            shards: tuple[int, ...] | None = (max(1, min(self.images_per_shard, n)), max(h, 1), max(w, 1))
        else:
            chunks = tuple(max(s, 1) for s in shape)
            shards = None
        return self._group(parent).create_array(name, shape=shape, dtype=dtype, chunks=chunks, shards=shards,
                                                compressors=self._compressors, fill_value=0,
                                                attributes={"unit": spec.unit, "frame": spec.frame})

    def _flush(self, path: str, total: int | None) -> None:
        """Write the pending images of stack ``path`` as one block of whole shards; ``total``
        (at close): the stack's final size, else the block is full and more may follow."""
        pending = self._pending[path]
        if not pending:
            return
        block = np.stack(pending)
        start = self._written[path]
        end = start + len(block)
        if path not in self._arrays:
            # A stack of fewer images than a shard has shards of its size (as write_group).
            self._arrays[path] = self._create(path, self._stacks[path], (end, *block.shape[1:]), block.dtype,
                                              n_images=total if total is not None else end)
        else:
            self._arrays[path].resize((end, *block.shape[1:]))
        target = self._arrays[path]
        if _all_images_nonzero(block):
            # zarr omits a chunk that equals the fill value (0), testing every chunk and the whole
            # shard bit by bit before it encodes; none is all zero here, so the test can be
            # skipped (the same bytes, ~2 ms less per 16-image block of depth).
            target = target.with_config({"write_empty_chunks": True})
        target[start:end] = block
        self._written[path] = end
        self._pending[path] = []

    def close(self, arrays: dict[str, Any], attrs: dict | None = None) -> None:
        """Write ``arrays`` (every array of the layout not streamed with ``add_image``) and the
        group's ``attrs``, after validating all of them against the layout and the stacks."""
        known = {p for p, _, _ in self._entries}
        unknown = sorted(set(arrays) - known)
        if unknown:
            raise LayoutError(f"arrays not in layout {self.spec.name!r}: {unknown}")
        streamed = {p for p in self._stacks if self.count(p)}
        twice = sorted(streamed & set(arrays))
        if twice:
            raise LayoutError(f"{twice}: streamed with add_image and handed to close")
        sizes = dict(self._sizes)
        for p in sorted(streamed):
            dim = str(self._stacks[p].shape[0])
            if sizes.setdefault(dim, self.count(p)) != self.count(p):
                raise LayoutError(f"{p}: dimension {dim!r} is {sizes[dim]} elsewhere, got {self.count(p)}")
        coerced: dict[str, np.ndarray] = {}
        for p, a, g in self._entries:
            if p in streamed:
                continue
            if p not in arrays:
                if g.optional:
                    continue
                raise LayoutError(f"missing array {p!r} of layout {self.spec.name!r}")
            coerced[p] = _coerce(p, a, arrays[p], sizes)
        root = self._group("")
        if attrs:
            root.attrs.update(attrs)
        for p, a, _ in self._entries:
            if p in streamed:
                self._flush(p, total=self.count(p))
            elif p in coerced:
                data = coerced[p]
                arr = self._create(p, a, data.shape, data.dtype)
                if not data.size:
                    continue
                if not is_image_stack(a):
                    arr[...] = data
                    continue
                for s in range(0, len(data), self.images_per_shard):  # whole shards, as add_image writes them
                    arr[s:s + self.images_per_shard] = data[s:s + self.images_per_shard]


def read_group(path: str | Path) -> zarr.Group:
    """Open a group read-only (local path or any fsspec URL zarr supports)."""
    return zarr.open_group(str(path), mode="r", zarr_format=3)


def read_arrays(group: zarr.Group, names: list[str]) -> dict[str, np.ndarray]:
    """Whole columns ``names`` ("sub/array" paths) as numpy arrays."""
    return {n: np.asarray(group[n][...]) for n in names}
