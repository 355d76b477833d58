"""Fast single-image reads of zarr-3 sharded image stacks (the layout ``pipeline.io.zarr_groups`` writes).

zarr-python spends ~2-4 ms per chunk on its async machinery on this machine, which
caps random access at well under 200 images/s. The image stacks are stored as
zarr-3 shards of one-image chunks with ``bytes`` + ``zstd`` inside and a
``bytes`` + ``crc32c`` index at the end of each shard (the zarr v3 sharding spec).
``ImageStackReader`` reads that exact layout directly: one cached index per shard
file, one ranged read and one zstd decode per image. Any other layout (or a missing
codec feature) falls back to zarr itself, and the tests check both paths return the
same bytes.
"""

from __future__ import annotations

import numcodecs
import numpy as np
from zarr.codecs import BytesCodec, Crc32cCodec, ShardingCodec, ZstdCodec
from zarr.codecs.sharding import ShardingCodecIndexLocation

_EMPTY = np.uint64(2**64 - 1)


class ImageStackReader:
    """``reader[i]`` -> (H, W) numpy image ``i`` of a 3-D zarr array ``array`` (n_images, H, W)."""

    def __init__(self, array, fs=None, base_path: str | None = None):
        self.array = array
        self._fs = fs
        self._base = base_path
        self._index: dict[int, np.ndarray] = {}
        self._plan = self._fast_plan()

    def _fast_plan(self):
        meta = self.array.metadata
        if self._fs is None or self._base is None or len(meta.codecs) != 1:
            return None
        sc = meta.codecs[0]
        if not isinstance(sc, ShardingCodec) or sc.index_location != ShardingCodecIndexLocation.end:
            return None
        inner, index = tuple(sc.codecs), tuple(sc.index_codecs)
        if not (len(inner) == 2 and isinstance(inner[0], BytesCodec) and isinstance(inner[1], ZstdCodec)):
            return None
        if not (len(index) == 2 and isinstance(index[0], BytesCodec) and isinstance(index[1], Crc32cCodec)):
            return None
        shape = tuple(self.array.shape)
        chunk = tuple(sc.chunk_shape)
        shard = tuple(meta.chunk_grid.chunk_shape)
        if len(shape) != 3 or chunk != (1, shape[1], shape[2]) or shard[1:] != shape[1:]:
            return None
        dtype = np.dtype(self.array.dtype).newbyteorder("<" if inner[0].endian.value == "little" else ">")
        return {"per_shard": shard[0], "hw": shape[1:], "dtype": dtype, "zstd": numcodecs.Zstd(),
                "fill": self.array.fill_value}

    def _shard_path(self, shard: int) -> str:
        key = self.array.metadata.encode_chunk_key((shard, 0, 0))
        return f"{self._base}/{key}"

    def _shard_index(self, shard: int) -> np.ndarray | None:
        if shard not in self._index:
            n = self._plan["per_shard"]
            size = 16 * n + 4
            path = self._shard_path(shard)
            try:
                total = self._fs.size(path)
            except FileNotFoundError:
                self._index[shard] = None
                return None
            raw = self._fs.cat_file(path, start=total - size, end=total)
            self._index[shard] = np.frombuffer(raw[:-4], dtype="<u8").reshape(n, 2)
        return self._index[shard]

    def __getitem__(self, i: int) -> np.ndarray:
        i = int(i)
        if self._plan is None:
            return np.asarray(self.array[i])
        p = self._plan
        shard, within = divmod(i, p["per_shard"])
        index = self._shard_index(shard)
        H, W = p["hw"]
        if index is None or index[within, 0] == _EMPTY:
            return np.full((H, W), p["fill"], dtype=self.array.dtype)
        off, nbytes = int(index[within, 0]), int(index[within, 1])
        raw = self._fs.cat_file(self._shard_path(shard), start=off, end=off + nbytes)
        img = np.frombuffer(p["zstd"].decode(raw), dtype=p["dtype"]).reshape(H, W)
        return img.astype(self.array.dtype)  # a writable copy (the decoded buffer is read-only)
