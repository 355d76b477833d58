"""The GP-net+ networks, their training loop, training log and NPZ checkpoints (PyTorch, optional).

Not the thesis network (a ResNet-50 encoder-decoder pre-trained on ImageNet, §5.3): networks small
enough to train on a CPU that produce the same output maps, trained with the same loss
(``training.losses``, eq. 5.3-5.7). Input: the loader's GP-net+ ``input`` (3, H, W) uint8 jet image of
the noisy depth over [0.2, 1.5] m, scaled to [0, 1], at the dataset's full resolution (640 × 480);
training runs on crops of it (``training.augment``: mirror flips, depth noise), evaluation on the full
image. Output maps (per pixel of the input, camera frame, OpenCV):

- ``gc`` (B, H, W): grasp confidence in [0, 1] (sigmoid);
- ``quat`` (B, 4, H, W): grasp orientation R_cam_grasp, wxyz, normalised;
- ``width`` (B, H, W): relative width ν = w / w_max in [0, 1] (sigmoid).

Architectures (``__arch__`` of a checkpoint, ``build_network``):

- ``{"kind": "unet", "widths": [16, 32, 64, 64], "norm": "batch"}`` (the default): a U-Net. Level i is
  a 3 × 3 stride-2 convolution and a 3 × 3 convolution with ``widths[i]`` features (normalisation,
  ReLU), so the
  deepest level sees the image at 1/16 of its resolution (a receptive field of ~200 px, an object
  and its surroundings at 0.5-1.5 m); the decoder upsamples (bilinear) and concatenates each skip
  level, back to 1/2 resolution, where a 1 × 1 convolution gives the 6 raw maps, upsampled
  (bilinear) to the input's resolution. Inputs are padded to a multiple of 2^levels.
  ``norm``: ``"batch"`` (BatchNorm; evaluated with its running statistics, so a pixel's output
  depends only on its receptive field, the same in a training crop and in the full image) or
  ``"group"`` (GroupNorm, the checkpoints written before ``norm`` existed: its statistics are taken
  over the whole input, so a network trained on 128 px crops answers differently on a 640 × 480
  image; measured on gpnet-sim-tabletop val images: floor pixels scored >= 0.29 at 0 % as a 128 px
  crop and at 70 % in the full image, the top proposals on the floor).
- ``{"kind": "fcn", "channels": 16, "layers": 3}``: ``layers`` 3 × 3 convolutions at full resolution
  (checkpoints written before the U-Net; a receptive field of 2·layers + 1 px).

Checkpoints are NPZ files (no pickle): every parameter as an array named by its state-dict key,
plus ``__arch__`` (JSON). ``load_checkpoint`` rebuilds the network. The training log
(``TrainLog``) is JSON.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from homegrasp.schemas.tolerances import NORM_FLOOR

from .augment import AugmentConfig, CompactImage, compact_image, training_sample
from .loader import GraspDataset
from .losses import gpnetplus_loss_torch

ARCH_KEY = "__arch__"


def _torch():
    try:
        import torch
    except ImportError as exc:  # optional dependency: fail only when used
        raise ImportError("the GP-net+ FCN needs PyTorch (pip install 'homegrasp[torch]')") from exc
    return torch


def _activations(torch, y):
    """(B, 6, H, W) raw maps -> (gc, quat, width) with the GP-net+ output activations."""
    gc = torch.sigmoid(y[:, 0])
    q = y[:, 1:5]
    q = q / q.norm(dim=1, keepdim=True).clamp_min(NORM_FLOOR)
    return gc, q, torch.sigmoid(y[:, 5])


def build_fcn(channels: int = 16, layers: int = 3) -> Any:
    """The plain FCN: ``layers`` 3 × 3 conv + ReLU blocks of ``channels`` features at full resolution,
    then a 1 × 1 conv to 6 raw maps (gc, 4 quaternion components, width); forward returns (gc, quat, width)."""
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
            self.arch = {"kind": "fcn", "channels": channels, "layers": layers}

        def forward(self, x):
            return _activations(torch, self.body(x))

    return GPNetPlusFCN()


NORMS = ("batch", "group")


def build_unet(widths: tuple[int, ...] | list[int] = (16, 32, 64, 64), norm: str = "group") -> Any:
    """The U-Net of the module docstring; forward maps (B, 3, H, W) float [0, 1] to (gc, quat, width)
    at (H, W). ``norm`` defaults to ``"group"`` so that an ``__arch__`` written before ``norm`` existed
    loads as the network it was; new networks are built with ``TrainConfig.arch``'s ``"batch"``."""
    torch = _torch()
    nn: Any = torch.nn
    F: Any = torch.nn.functional
    widths = [int(w) for w in widths]
    if not widths or min(widths) < 4:
        raise ValueError(f"U-Net widths must be at least 4 features per level, got {widths}")
    if norm not in NORMS:
        raise ValueError(f"unknown U-Net norm {norm!r} ({' | '.join(NORMS)})")

    def block(c_in: int, c_out: int, stride: int = 1):
        layer = nn.BatchNorm2d(c_out) if norm == "batch" else nn.GroupNorm(min(8, c_out // 4), c_out)
        return [nn.Conv2d(c_in, c_out, 3, stride=stride, padding=1), layer, nn.ReLU(inplace=True)]

    class GPNetPlusUNet(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            c_prev = 3
            self.down = nn.ModuleList()
            for w in widths:
                self.down.append(nn.Sequential(*block(c_prev, w, 2), *block(w, w)))
                c_prev = w
            self.up = nn.ModuleList(nn.Sequential(*block(widths[i + 1] + widths[i], widths[i]))
                                    for i in range(len(widths) - 2, -1, -1))
            self.head = nn.Conv2d(widths[0], 6, 1)
            self.arch = {"kind": "unet", "widths": widths, "norm": norm}

        def forward(self, x):
            H, W = x.shape[-2:]
            m = 2 ** len(widths)
            pad_h, pad_w = (-H) % m, (-W) % m
            if pad_h or pad_w:
                x = F.pad(x, (0, pad_w, 0, pad_h))
            skips = []
            for d in self.down:
                x = d(x)
                skips.append(x)
            for i, u in zip(range(len(widths) - 2, -1, -1), self.up):
                x = F.interpolate(x, size=skips[i].shape[-2:], mode="bilinear", align_corners=False)
                x = u(torch.cat([x, skips[i]], dim=1))
            y = F.interpolate(self.head(x), scale_factor=2, mode="bilinear", align_corners=False)
            return _activations(torch, y[:, :, :H, :W])

    return GPNetPlusUNet()


def build_network(arch: dict) -> Any:
    """The network of an ``__arch__`` record (a record without ``kind`` is the plain FCN)."""
    arch = dict(arch)
    kind = arch.pop("kind", "fcn")
    if kind == "unet":
        return build_unet(**arch)
    if kind == "fcn":
        return build_fcn(**arch)
    raise ValueError(f"unknown GP-net+ architecture {kind!r} (unet | fcn)")


@dataclass(frozen=True)
class TrainConfig:
    """A training run: ``steps`` Adam steps of ``batch`` augmented crops (``augment``), the learning rate
    decaying from ``lr`` to ``lr_final`` (cosine), the GP-net+ loss; an epoch is one crop of every
    training image; the validation loss (full val images, no augmentation) after at most
    ``val_points`` epochs, evenly spread, always after the last; ``threads`` torch threads."""

    steps: int = 600
    batch: int = 8
    lr: float = 0.001
    lr_final: float = 0.0001
    seed: int = 0
    arch: dict = field(default_factory=lambda: {"kind": "unet", "widths": [16, 32, 64, 64], "norm": "batch"})
    augment: AugmentConfig = AugmentConfig()
    depth_range: tuple[float, float] = (0.2, 1.5)
    val_points: int = 8
    threads: int = 1
    device: str = "cpu"

    def to_json(self) -> dict:
        return asdict(self)


@dataclass
class TrainLog:
    """What a training run did: per step the loss terms of its batch (``step_*``: mean over crops),
    per epoch the mean training terms and the validation terms (``None`` where not evaluated),
    CPU seconds (process time of the loop) and the configuration. JSON via ``to_json``."""

    config: dict
    images: int
    val_images: int
    step_loss: list[float] = field(default_factory=list)
    step_success: list[float] = field(default_factory=list)
    step_negative: list[float] = field(default_factory=list)
    step_config: list[float] = field(default_factory=list)
    epochs: list[dict] = field(default_factory=list)
    cpu_s: float = 0.0
    wall_s: float = 0.0

    def to_json(self) -> dict:
        return asdict(self)


LOSS_TERMS = ("loss", "success", "negative", "config")


def _batch_tensors(torch, samples: list[dict[str, np.ndarray]], device: str = "cpu") -> dict:
    return {k: torch.from_numpy(np.stack([s[k] for s in samples])).to(device)
            for k in ("input", "success", "negative", "quat", "width")}


IN_MEMORY_IMAGES = 2000  # up to this many training images are held in memory (~0.9 MB each), more are read per step


def image_order(n_images: int, subset_seed: int | None = None) -> np.ndarray:
    """The order in which a split's ``n_images`` images enter a training set: the loader's order (sorted
    shards, then image order) without ``subset_seed``, else a permutation drawn from it. The first N of
    the order are the training set of size N, so the sets of a learning curve are nested; a permutation
    spreads a small N over the split's objects (a tabletop split is sorted by object, so its first 250
    images are a handful of objects)."""
    if subset_seed is None:
        return np.arange(n_images)
    return np.random.default_rng([int(subset_seed), n_images]).permutation(n_images)


class StreamedImages(Sequence):
    """Images ``rows`` of a ``GraspDataset`` as ``CompactImage``s, read from the root on each access."""

    def __init__(self, ds: GraspDataset, rows: np.ndarray):
        self.ds, self.rows = ds, np.asarray(rows)

    def __len__(self) -> int:
        return len(self.rows)

    def __getitem__(self, i):
        if not 0 <= i < len(self.rows):
            raise IndexError(i)
        return compact_image(self.ds[int(self.rows[i])])


def load_training_images(root: str, split: str, images: int | None = None, balanced: str | None = None,
                         depth_range: tuple[float, float] = (0.2, 1.5), subset_seed: int | None = None
                         ) -> Sequence[CompactImage]:
    """The first ``images`` images (all: None) of ``split`` in ``image_order`` (the loader's order, or
    with ``subset_seed`` a seeded permutation of it) as ``CompactImage``s: the nested training sets of a
    learning curve. Held in memory up to ``IN_MEMORY_IMAGES``, streamed from the root beyond."""
    ds = GraspDataset(root, split, balanced=balanced, depth_range=depth_range)
    n = len(ds) if images is None else min(images, len(ds))
    index = image_order(len(ds), subset_seed)[:n]
    if n > IN_MEMORY_IMAGES:
        return StreamedImages(ds, index)
    return [compact_image(ds[int(i)]) for i in index]


def load_validation_items(root: str, split: str, images: int, depth_range: tuple[float, float] = (0.2, 1.5)
                          ) -> list[dict[str, np.ndarray]]:
    """``images`` loader items of ``split`` evenly spread over it (none if the split is empty)."""
    ds = GraspDataset(root, split, depth_range=depth_range)
    if not len(ds) or images <= 0:
        return []
    idx = np.unique(np.linspace(0, len(ds) - 1, min(images, len(ds))).round().astype(int))
    return [ds[int(i)] for i in idx]


def loss_terms(net: Any, batch: dict) -> dict:
    """The GP-net+ loss (``training.losses``) of ``net`` on a batch of loader-style arrays (tensors)."""
    gc, q, nu = net(batch["input"].float() / 255.0)
    return gpnetplus_loss_torch(gc, q, nu, batch["success"], batch["negative"], batch["quat"], batch["width"])


def validation_loss(net: Any, items: list[dict[str, np.ndarray]], device: str = "cpu") -> dict[str, float]:
    """Mean GP-net+ loss terms of ``net`` over full loader items (one image at a time, no augmentation)."""
    torch = _torch()
    sums = dict.fromkeys(LOSS_TERMS, 0.0)
    net.eval()
    with torch.no_grad():
        for it in items:
            out = loss_terms(net, _batch_tensors(torch, [it], device))
            for k in LOSS_TERMS:
                sums[k] += float(out[k])
    net.train()
    return {k: v / max(1, len(items)) for k, v in sums.items()}


def _val_epochs(epochs: int, points: int) -> set[int]:
    if points <= 0:
        return {epochs - 1}
    return {int(round(x)) for x in np.linspace(epochs - 1, 0, min(points, epochs), endpoint=True)} | {epochs - 1}


def train_gpnetplus(images: Sequence[CompactImage], val_items: list[dict[str, np.ndarray]], cfg: TrainConfig,
                    echo=None) -> tuple[Any, TrainLog]:
    """Train a fresh network (``cfg.arch``, initial weights from ``cfg.seed``) on ``images``
    (``training.augment.compact_image`` of loader items) and return it with its ``TrainLog``.
    ``val_items`` are full loader items (the validation split). With ``cfg.steps`` = 0 the network
    keeps its random initial weights (the untrained baseline of the same architecture)."""
    torch = _torch()
    if not images:
        raise ValueError("no training images")
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    net = build_network(cfg.arch).to(cfg.device)
    net.train()
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, cfg.steps), eta_min=cfg.lr_final)
    per_epoch = -(-len(images) // cfg.batch)
    n_epochs = -(-cfg.steps // per_epoch)
    val_at = _val_epochs(n_epochs, cfg.val_points)
    log = TrainLog(config=cfg.to_json(), images=len(images), val_images=len(val_items))
    cpu0, wall0 = time.process_time(), time.perf_counter()
    step = 0
    for epoch in range(n_epochs):
        order = rng.permutation(len(images))
        sums = dict.fromkeys(LOSS_TERMS, 0.0)
        steps_here = 0
        for b in range(per_epoch):
            if step >= cfg.steps:
                break
            idx = order[b * cfg.batch:(b + 1) * cfg.batch]
            samples = [training_sample(images[i], cfg.augment, cfg.depth_range, rng) for i in idx]
            out = loss_terms(net, _batch_tensors(torch, samples, cfg.device))
            opt.zero_grad()
            out["loss"].backward()
            opt.step()
            sched.step()
            vals = {k: float(out[k].detach()) for k in LOSS_TERMS}
            for k in LOSS_TERMS:
                sums[k] += vals[k]
            log.step_loss.append(vals["loss"])
            log.step_success.append(vals["success"])
            log.step_negative.append(vals["negative"])
            log.step_config.append(vals["config"])
            step += 1
            steps_here += 1
        entry: dict = {"epoch": epoch, "steps": step, "train": {k: v / max(1, steps_here) for k, v in sums.items()},
                       "val": validation_loss(net, val_items, cfg.device) if (epoch in val_at and val_items) else None,
                       "cpu_s": time.process_time() - cpu0, "lr": float(opt.param_groups[0]["lr"])}
        log.epochs.append(entry)
        if echo is not None:
            v = entry["val"]
            echo(f"epoch {epoch + 1}/{n_epochs}: step {step}, train loss {entry['train']['loss']:.2f}"
                 + (f", val loss {v['loss']:.2f}" if v else "") + f" ({entry['cpu_s']:.0f} CPU-s)")
    log.cpu_s = time.process_time() - cpu0
    log.wall_s = time.perf_counter() - wall0
    net = net.cpu()
    net.eval()
    return net, log


def write_train_log(log: TrainLog, path: str | Path) -> Path:
    """The training log as JSON (sorted keys)."""
    path = Path(path)
    path.write_text(json.dumps(log.to_json(), sort_keys=True) + "\n")
    return path


def read_train_log(path: str | Path) -> dict:
    return json.loads(Path(path).read_text())


def save_checkpoint(net: Any, path: str | Path) -> Path:
    """Write ``net``'s parameters and architecture to an NPZ file."""
    arrays = {k: v.detach().cpu().numpy() for k, v in net.state_dict().items()}
    arrays[ARCH_KEY] = np.frombuffer(json.dumps(net.arch, sort_keys=True).encode(), dtype=np.uint8)
    path = Path(path)
    with path.open("wb") as f:
        np.savez(f, **arrays)
    return path


def load_checkpoint(path: str | Path) -> Any:
    """The network of an NPZ checkpoint written by ``save_checkpoint`` (eval mode)."""
    torch = _torch()
    with np.load(Path(path), allow_pickle=False) as data:
        if ARCH_KEY not in data:
            raise ValueError(f"{path} is not a GP-net+ checkpoint (no {ARCH_KEY})")
        arch = json.loads(bytes(data[ARCH_KEY]).decode())
        state = {k: torch.from_numpy(np.array(data[k])) for k in data.files if k != ARCH_KEY}
    net = build_network(arch)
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
