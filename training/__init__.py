"""Thin training package: read a homegrasp root as GP-net+ / VGQ-CNN samples (numpy + scipy + zarr only).

Torch integration (``training.torch_dataset``) and the torch loss are optional.
"""

from .loader import GraspDataset
from .losses import gpnetplus_loss_numpy

__all__ = ["GraspDataset", "gpnetplus_loss_numpy"]
