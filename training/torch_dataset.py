"""Optional PyTorch integration: a map-style ``Dataset`` over ``training.loader.GraspDataset``.

Usable with ``torch.utils.data.DataLoader(num_workers=N)``: the dataset holds only
its parameters and the item index; each worker process opens the store itself on
its first item (the process id is checked, so nothing opened in the parent is
shared). Items are dicts of tensors:

- GP-net+: ``input`` (3, H, W) float32 in [0, 1] (jet / 255), ``success``/``negative``
  (H, W) bool, ``quat`` (4, H, W) float32, ``width`` (H, W) float32, ``depth`` (H, W);
- VGQ-CNN: ``image`` (1, 32, 32) float32 depth (m), ``z`` (), ``quat`` (4,), ``success`` ();

plus the string/int ids, which the default collate turns into lists.
Without PyTorch installed, constructing the dataset raises an ImportError saying so.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from .loader import GraspDataset

try:
    import torch
    from torch.utils.data import Dataset as _Base
except ImportError:  # optional dependency
    torch = None
    _Base = object


class TorchGraspDataset(_Base):
    def __init__(self, root: str, split: str, **kwargs: Any):
        if torch is None:
            raise ImportError("training.torch_dataset needs PyTorch (pip install torch)")
        self.root, self.split, self.kwargs = str(root), split, dict(kwargs)
        self._length = len(GraspDataset(self.root, split, **kwargs))
        self._ds: GraspDataset | None = None
        self._pid: int | None = None

    def _dataset(self) -> GraspDataset:
        if self._ds is None or self._pid != os.getpid():
            self._ds = GraspDataset(self.root, self.split, **self.kwargs)
            self._pid = os.getpid()
        return self._ds

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_ds"], state["_pid"] = None, None  # a spawned worker opens the store itself
        return state

    def __len__(self) -> int:
        return self._length

    def __getitem__(self, i: int) -> dict[str, Any]:
        item = self._dataset()[int(i)]
        out: dict[str, Any] = {}
        for k, v in item.items():
            if k == "input":
                out[k] = torch.from_numpy(v.astype(np.float32) / np.float32(255.0))
            elif k == "image":
                out[k] = torch.from_numpy(np.ascontiguousarray(v, dtype=np.float32))[None]
            elif isinstance(v, np.ndarray):
                out[k] = torch.from_numpy(np.ascontiguousarray(v))
            elif isinstance(v, (bool, np.bool_)):
                out[k] = torch.tensor(bool(v))
            elif isinstance(v, np.floating):
                out[k] = torch.tensor(float(v), dtype=torch.float32)
            else:
                out[k] = v
        return out
