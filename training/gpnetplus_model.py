"""A small fully-convolutional GP-net+ model, its training loop and its NPZ checkpoints (PyTorch, optional).

Not the thesis network (a ResNet-50 encoder-decoder): a few 3 × 3 convolutions that produce
the same output maps, enough to test the path train → evaluate end to end
(``training/README.md``). Input: the loader's GP-net+ ``input`` (3, H, W) uint8 jet image,
scaled to [0, 1]. Output maps (per pixel, camera frame, OpenCV):

- ``gc`` (B, H, W): grasp confidence in [0, 1] (sigmoid);
- ``quat`` (B, 4, H, W): grasp orientation R_cam_grasp, wxyz, normalised;
- ``width`` (B, H, W): relative width ν = w / w_max in [0, 1] (sigmoid).

Checkpoints are NPZ files (no pickle): every parameter as an array named by its state-dict
key, plus ``__arch__`` (JSON: the layer widths). ``load_checkpoint`` rebuilds the network.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from homegrasp.schemas.tolerances import NORM_FLOOR

from .losses import gpnetplus_loss_torch

ARCH_KEY = "__arch__"


def _torch():
    try:
        import torch
    except ImportError as exc:  # optional dependency: fail only when used
        raise ImportError("the GP-net+ FCN needs PyTorch (pip install 'homegrasp[torch]')") from exc
    return torch


def build_fcn(channels: int = 16, layers: int = 3) -> Any:
    """The FCN: ``layers`` 3 × 3 conv + ReLU blocks of ``channels`` features, then a 1 × 1 conv to
    6 raw maps (gc, 4 quaternion components, width). ``forward`` of ``GPNetPlusFCN`` applies the
    output activations and returns (gc, quat, width)."""
    torch = _torch()
    nn: Any = torch.nn

    class GPNetPlusFCN(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            blocks: list = []
            c_in = 3
            for _ in range(layers):
                blocks += [nn.Conv2d(c_in, channels, 3, padding=1), nn.ReLU()]
                c_in = channels
            blocks.append(nn.Conv2d(c_in, 6, 1))
            self.body = nn.Sequential(*blocks)
            self.arch = {"channels": channels, "layers": layers}

        def forward(self, x):
            y = self.body(x)
            gc = torch.sigmoid(y[:, 0])
            q = y[:, 1:5]
            q = q / q.norm(dim=1, keepdim=True).clamp_min(NORM_FLOOR)
            return gc, q, torch.sigmoid(y[:, 5])

    return GPNetPlusFCN()


def train_fcn(items: list[dict[str, np.ndarray]], steps: int = 200, lr: float = 3e-3, seed: int = 0,
              channels: int = 16, layers: int = 3) -> tuple[Any, list[float]]:
    """Train a fresh FCN on GP-net+ loader items (``GraspDataset`` view "gpnetplus") with the GP-net+
    loss (``training.losses``), full batch, Adam. Returns (network, loss per step)."""
    torch = _torch()
    torch.manual_seed(seed)
    net = build_fcn(channels, layers)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    batch = {k: torch.from_numpy(np.stack([np.asarray(it[k]) for it in items]))
             for k in ("input", "success", "negative", "quat", "width")}
    x = batch["input"].float() / 255.0
    losses = []
    for _ in range(steps):
        gc, q, nu = net(x)
        out = gpnetplus_loss_torch(gc, q, nu, batch["success"], batch["negative"], batch["quat"], batch["width"])
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
        losses.append(float(out["loss"].detach()))
    return net, losses


def save_checkpoint(net: Any, path: str | Path) -> Path:
    """Write ``net``'s parameters and architecture to an NPZ file."""
    arrays = {k: v.detach().cpu().numpy() for k, v in net.state_dict().items()}
    arrays[ARCH_KEY] = np.frombuffer(json.dumps(net.arch, sort_keys=True).encode(), dtype=np.uint8)
    path = Path(path)
    with path.open("wb") as f:
        np.savez(f, **arrays)
    return path


def load_checkpoint(path: str | Path) -> Any:
    """The FCN of an NPZ checkpoint written by ``save_checkpoint`` (eval mode)."""
    torch = _torch()
    with np.load(Path(path), allow_pickle=False) as data:
        if ARCH_KEY not in data:
            raise ValueError(f"{path} is not a GP-net+ FCN checkpoint (no {ARCH_KEY})")
        arch = json.loads(bytes(data[ARCH_KEY]).decode())
        state = {k: torch.from_numpy(np.array(data[k])) for k in data.files if k != ARCH_KEY}
    net = build_fcn(**arch)
    net.load_state_dict(state)
    net.eval()
    return net


def predict_maps(net: Any, jet_chw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run ``net`` (any module whose forward maps (B, 3, H, W) float [0, 1] to (gc, quat, width)) on one
    (3, H, W) uint8 jet image; returns gc (H, W), quat (4, H, W), width (H, W) as float64 arrays."""
    torch = _torch()
    with torch.no_grad():
        gc, q, nu = net(torch.from_numpy(np.ascontiguousarray(jet_chw)[None]).float() / 255.0)
    return gc[0].double().numpy(), q[0].double().numpy(), nu[0].double().numpy()
