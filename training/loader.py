"""A thin, map-style reader of a homegrasp dataset root for training (numpy + scipy + zarr + fsspec only).

``GraspDataset(root, split, view=...)`` finds the committed ``scenes.simulate`` shards
of ``split`` (units with a done record under ``_homegrasp/done/``), optionally
restricted to a balanced view (``<root>/dataset.balance/<name>.<split>/``), and serves

- ``view="gpnetplus"``: one item per image (see ``training.views.gpnetplus_targets``):
  ``input`` (3, H, W) uint8 RGB jet (channel-first, ``training.colormap``) of the noisy depth over ``depth_range``, ``depth``
  (H, W) float32, ``success``/``negative`` (H, W) bool, ``quat`` (4, H, W) float32,
  ``width`` (H, W) float32 ν = w / w_max (quaternions turned so that the closing axis points from
  the visible contact to the hidden one, ``training.views.visible_first``), ``K`` (3, 3) the image's intrinsics, plus
  ``shard``/``image_row`` ids. A successful grasp whose pixel's noisy depth lies more than
  ``max_contact_error_m`` (0.01 m, the projection's tolerance; None: keep all) from its visible
  contact's depth is left unlabelled: the input shows another surface there. A balanced
  view keeps the images with at least one selected grasp and only their selected
  grasps (background negatives stay).
- ``view="vgqcnn"``: one item per grasp: ``image`` (32, 32) float32 noisy-depth crop
  centred on the projected TCP (``training.views.vgqcnn_crop``), ``z`` = ‖TCP‖ (m),
  ``quat`` (4,), ``success``, plus ids.

``root`` is a local path or any fsspec URL (``s3://bucket/prefix``: credentials and
endpoint from the usual s3fs/botocore configuration, e.g. ``AWS_ENDPOINT_URL``); units
are found through their done records, which on an object store name the unit's attempt
prefix (``schemas/LAYOUT.md``). Nothing is opened until first use, and a
copy handed to another process opens the store itself (open handles are not copied).
w_max defaults to ``gripper.max_opening_m`` of the configuration stored in the root's
attributes.
"""

from __future__ import annotations

import json
from collections import OrderedDict
from typing import Any

import numpy as np
import zarr

from homegrasp.schemas.layout import done_relpath, unit_relpath

from .colormap import depth_to_jet
from .fastread import ImageStackReader
from .views import gpnetplus_targets, vgqcnn_crop

SCENES_STAGE = "scenes.simulate"
BALANCE_STAGE = "dataset.balance"
META = "_homegrasp"
GRASP_COLUMNS_GPNET = ("grasps/uv", "grasps/quat_cam", "grasps/width", "grasps/success", "grasps/psi",
                       "grasps/contact_depth", "grasps/tcp_cam")
MAX_CONTACT_ERROR_M = 0.01  # success labels where the noisy depth is further than this from the contact: dropped
GRASP_COLUMNS_VGQ = ("grasps/tcp_cam", "grasps/quat_cam", "grasps/success")


def _join(root: str, *parts: str) -> str:
    return "/".join([root.rstrip("/"), *parts])


def _fs(root: str):
    import fsspec

    return fsspec.core.url_to_fs(root)


def committed_keys(root: str, stage: str) -> list[str]:
    """Sorted keys of ``stage`` with a done record (the engine writes it after the unit is in place)."""
    fs, path = _fs(root)
    folder = _join(path, META, "done", stage)
    if not fs.exists(folder):
        return []
    return sorted(p.rsplit("/", 1)[-1][:-5] for p in fs.ls(folder, detail=False) if p.endswith(".json"))


def unit_url(root: str, stage: str, key: str) -> str:
    """Where the committed unit ``stage/key`` lives: resolved through its done record (on an
    object-store root the record names the unit's attempt prefix; never found by listing)."""
    fs, path = _fs(root)
    try:
        attempt = json.loads(fs.cat_file(_join(path, done_relpath(stage, key)))).get("attempt", "")
    except FileNotFoundError:
        raise FileNotFoundError(f"{root}: {stage}/{key} has no done record (not committed)") from None
    return _join(root, unit_relpath(stage, key, attempt))


def root_config(root: str) -> dict:
    """The configuration stored in the root group's attributes (``schemas.records.RootAttrs.config``)."""
    return dict(zarr.open_group(root, mode="r", zarr_format=3).attrs.get("config", {}))


class _Shard:
    """Lazily opened arrays and cached whole columns of one shard."""

    def __init__(self, url: str):
        self.url = url
        self._group: zarr.Group | None = None
        self._arrays: dict[str, Any] = {}
        self._readers: dict[str, ImageStackReader] = {}

    def image_reader(self, name: str) -> ImageStackReader:
        if name not in self._readers:
            fs, path = _fs(self.url)
            self._readers[name] = ImageStackReader(self.array(name), fs, _join(path, name))
        return self._readers[name]

    def group(self) -> zarr.Group:
        if self._group is None:
            self._group = zarr.open_group(self.url, mode="r", zarr_format=3)
        return self._group

    def array(self, name: str):
        if name not in self._arrays:
            self._arrays[name] = self.group()[name]
        return self._arrays[name]

    def column(self, name: str) -> np.ndarray:
        return np.asarray(self.array(name)[...])


class GraspDataset:
    """Map-style dataset over one split of a homegrasp root (see the module docstring)."""

    def __init__(self, root: str, split: str, view: str = "gpnetplus", balanced: str | None = None,
                 depth_range: tuple[float, float] = (0.2, 1.5), max_opening_m: float | None = None,
                 crop_px: float | None = None, align: bool = True, cache_shards: int = 32,
                 max_contact_error_m: float | None = MAX_CONTACT_ERROR_M):
        if view not in ("gpnetplus", "vgqcnn"):
            raise ValueError(f"view must be 'gpnetplus' or 'vgqcnn', got {view!r}")
        if not depth_range[0] < depth_range[1]:
            raise ValueError(f"depth_range must be increasing, got {depth_range}")
        self.root = str(root).rstrip("/")
        self.split = split
        self.view = view
        self.balanced = balanced
        self.depth_range = (float(depth_range[0]), float(depth_range[1]))
        if max_opening_m is None:
            cfg = root_config(self.root)
            max_opening_m = cfg.get("gripper", {}).get("max_opening_m")
            if max_opening_m is None:
                raise ValueError(f"{self.root}: no gripper.max_opening_m in the root attributes; pass max_opening_m")
        self.max_opening_m = float(max_opening_m)
        self.crop_px = crop_px
        self.align = align
        self.max_contact_error_m = max_contact_error_m
        self._cache_size = cache_shards
        self._columns: OrderedDict[tuple[int, str], dict[str, np.ndarray]] = OrderedDict()
        self._shards: list[_Shard] | None = None
        self._index()

    # -- discovery ------------------------------------------------------------------
    def _index(self) -> None:
        selected: dict[int, np.ndarray] = {}
        if self.balanced is not None:
            if f"{self.balanced}.{self.split}" not in committed_keys(self.root, BALANCE_STAGE):
                raise FileNotFoundError(f"balanced view {self.balanced!r} of split {self.split!r} is not committed")
            sel_url = unit_url(self.root, BALANCE_STAGE, f"{self.balanced}.{self.split}")
            group = zarr.open_group(sel_url, mode="r", zarr_format=3)
            self.shard_keys = list(group.attrs["shard_keys"])
            shard_col = np.asarray(group["shard"][...])
            rows = np.asarray(group["grasp_row"][...])
            for s in range(len(self.shard_keys)):
                selected[s] = rows[shard_col == s]
        else:
            self.shard_keys = [k for k in committed_keys(self.root, SCENES_STAGE) if self._shard_split(k) == self.split]
        self._selected = selected
        self._offsets = [self._shard(s).column("images/grasp_offsets").astype(np.int64)
                         for s in range(len(self.shard_keys))]
        items = []
        for s, off in enumerate(self._offsets):
            n_img = len(off) - 1
            if self.view == "gpnetplus":
                if self.balanced is None:
                    imgs = np.arange(n_img)
                else:
                    imgs = np.unique(np.searchsorted(off, selected[s], side="right") - 1)
                items.append(np.stack([np.full(len(imgs), s), imgs], 1))
            else:
                grows = np.arange(off[-1]) if self.balanced is None else selected[s]
                imgs = np.searchsorted(off, grows, side="right") - 1
                items.append(np.stack([np.full(len(grows), s), imgs, grows], 1))
        width = 2 if self.view == "gpnetplus" else 3
        self._items = np.concatenate(items).astype(np.int64) if items else np.zeros((0, width), np.int64)

    def _shard_split(self, key: str) -> str | None:
        scenes = self._shard_by_key(key).group().attrs.get("scenes", [])
        splits = {sc.get("split") for sc in scenes}
        return splits.pop() if len(splits) == 1 else None

    def _shard_by_key(self, key: str) -> _Shard:
        return _Shard(unit_url(self.root, SCENES_STAGE, key))

    def _shard(self, s: int) -> _Shard:
        if self._shards is None:
            self._shards = [self._shard_by_key(k) for k in self.shard_keys]
        return self._shards[s]

    def _grasp_columns(self, s: int, names: tuple[str, ...]) -> dict[str, np.ndarray]:
        key = (s, names[0])
        cols = self._columns.get(key)
        if cols is None:
            sh = self._shard(s)
            cols = {n: sh.column(n) for n in names}
            cols["images/intrinsics"] = sh.column("images/intrinsics")
            self._columns[key] = cols
            if len(self._columns) > self._cache_size:
                self._columns.popitem(last=False)
        else:
            self._columns.move_to_end(key)
        return cols

    # -- process hand-over: never copy open handles or caches ----------------------
    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_shards"] = None
        state["_columns"] = OrderedDict()
        return state

    # -- map-style access -----------------------------------------------------------
    def __len__(self) -> int:
        return len(self._items)

    def __getitem__(self, i: int) -> dict[str, Any]:
        if not -len(self) <= i < len(self):
            raise IndexError(i)
        return self._gpnetplus(*self._items[i]) if self.view == "gpnetplus" else self._vgqcnn(*self._items[i])

    def _rows(self, s: int, m: int) -> np.ndarray:
        lo, hi = self._offsets[s][m], self._offsets[s][m + 1]
        if self.balanced is None:
            return np.arange(lo, hi)
        sel = self._selected[s]
        return sel[(sel >= lo) & (sel < hi)]

    def _gpnetplus(self, s: int, m: int) -> dict[str, Any]:
        sh = self._shard(s)
        depth = sh.image_reader("images/depth_noisy")[m]
        seg = sh.image_reader("images/segmentation")[m]
        cols = self._grasp_columns(s, GRASP_COLUMNS_GPNET)
        r = self._rows(s, m)
        targets = gpnetplus_targets(depth, seg, cols["grasps/uv"][r], cols["grasps/quat_cam"][r],
                                    cols["grasps/width"][r], cols["grasps/success"][r], cols["grasps/psi"][r],
                                    self.max_opening_m, self.depth_range, cols["grasps/contact_depth"][r],
                                    self.max_contact_error_m, cols["grasps/tcp_cam"][r])
        return {"input": depth_to_jet(depth, self.depth_range, channels_first=True),
                "depth": depth.astype(np.float32, copy=False), **targets,
                "K": np.asarray(cols["images/intrinsics"][m], dtype=np.float64),
                "shard": self.shard_keys[s], "image_row": int(m)}

    def _vgqcnn(self, s: int, m: int, g: int) -> dict[str, Any]:
        sh = self._shard(s)
        depth = sh.image_reader("images/depth_noisy")[m]
        cols = self._grasp_columns(s, GRASP_COLUMNS_VGQ)
        crop_px = self.crop_px if self.crop_px is not None else 96.0 * depth.shape[1] / 640.0
        tcp = cols["grasps/tcp_cam"][g].astype(np.float64)
        crop, q, theta = vgqcnn_crop(depth, cols["images/intrinsics"][m], tcp, cols["grasps/quat_cam"][g],
                                     crop_px, 32, self.align)
        return {"image": crop, "z": np.float32(np.linalg.norm(tcp)), "quat": q,
                "success": bool(cols["grasps/success"][g]), "theta": np.float32(theta),
                "shard": self.shard_keys[s], "image_row": int(m), "grasp_row": int(g)}

    def describe(self) -> str:
        return json.dumps({"root": self.root, "split": self.split, "view": self.view, "balanced": self.balanced,
                           "shards": len(self.shard_keys), "items": len(self)})
