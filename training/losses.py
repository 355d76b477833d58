"""Reference GP-net+ loss (thesis eq. 5.3-5.7) on the loader's targets, in numpy and (optionally) torch.

Shapes: grasp confidence, relative width and masks (B, H, W) or (H, W); quaternions
(B, 4, H, W) or (4, H, W), wxyz. Predicted quaternions are normalised here (the
network's output layer normalises them too). Per image, every term is a sum over
pixels as in the thesis; a batch is averaged over its images.

    a(r, r̂)  = (2/π) arccos |r·r̂|                                   angular distance in [0, 1]
    gc        = 1 - min(1, 2 (a + |ν - ν̂|))  on success pixels, else 0   (5.3), a target: no gradient
    L_succ    = Σ 1_succ (gc - ĝc)²                                     (5.4)
    L_neg     = Σ 1_neg ĝc²                                             (5.5)
    L_config  = Σ 1_succ (1 - |r·r̂| + (ν - ν̂)²)                        (5.6)
    loss      = λ_succ L_succ + λ_neg L_neg + λ_config L_config          (5.7), λ = 100, 1, 2
"""

from __future__ import annotations

import numpy as np

from homegrasp.schemas.tolerances import NORM_FLOOR

LAMBDA_SUCCESS = 100.0
LAMBDA_NEGATIVE = 1.0
LAMBDA_CONFIG = 2.0


def _batched(x: np.ndarray, spatial: int) -> np.ndarray:
    x = np.asarray(x)
    return x[None] if x.ndim == spatial else x


def grasp_confidence_numpy(quat: np.ndarray, pred_quat: np.ndarray, width: np.ndarray, pred_width: np.ndarray,
                           success: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 5.3. quat/pred_quat (B, 4, H, W); width/pred_width/success (B, H, W).

    Returns (gc (B, H, W) float64, |r·r̂| (B, H, W) float64)."""
    r_hat = pred_quat / np.maximum(np.linalg.norm(pred_quat, axis=1, keepdims=True), NORM_FLOOR)
    dot = np.abs(np.sum(quat * r_hat, axis=1))
    a = (2.0 / np.pi) * np.arccos(np.clip(dot, 0.0, 1.0))
    gc = np.where(success, 1.0 - np.minimum(1.0, 2.0 * (a + np.abs(width - pred_width))), 0.0)
    return gc, dot


def gpnetplus_loss_numpy(pred_gc: np.ndarray, pred_quat: np.ndarray, pred_width: np.ndarray, success: np.ndarray,
                         negative: np.ndarray, quat: np.ndarray, width: np.ndarray,
                         lambda_success: float = LAMBDA_SUCCESS, lambda_negative: float = LAMBDA_NEGATIVE,
                         lambda_config: float = LAMBDA_CONFIG) -> dict[str, float]:
    """GP-net+ loss of predictions against targets (see module docstring). Returns all terms as floats."""
    pred_gc = _batched(pred_gc, 2).astype(np.float64)
    pred_width = _batched(pred_width, 2).astype(np.float64)
    pred_quat = _batched(pred_quat, 3).astype(np.float64)
    success = _batched(success, 2).astype(bool)
    negative = _batched(negative, 2).astype(bool)
    quat = _batched(quat, 3).astype(np.float64)
    width = _batched(width, 2).astype(np.float64)
    gc, dot = grasp_confidence_numpy(quat, pred_quat, width, pred_width, success)
    n = pred_gc.shape[0]
    l_succ = float(np.sum(success * (gc - pred_gc) ** 2)) / n
    l_neg = float(np.sum(negative * pred_gc ** 2)) / n
    l_config = float(np.sum(success * (1.0 - dot + (width - pred_width) ** 2))) / n
    total = lambda_success * l_succ + lambda_negative * l_neg + lambda_config * l_config
    return {"loss": total, "success": l_succ, "negative": l_neg, "config": l_config}


def gpnetplus_loss_torch(pred_gc, pred_quat, pred_width, success, negative, quat, width,
                         lambda_success: float = LAMBDA_SUCCESS, lambda_negative: float = LAMBDA_NEGATIVE,
                         lambda_config: float = LAMBDA_CONFIG) -> dict:
    """The same loss on (B, ...) torch tensors; ``loss`` is differentiable, gc is a detached target."""
    try:
        import torch
    except ImportError as exc:  # optional dependency: fail only when used
        raise ImportError("gpnetplus_loss_torch needs PyTorch (pip install torch)") from exc
    success = success.to(pred_gc.dtype)
    negative = negative.to(pred_gc.dtype)
    quat = quat.to(pred_gc.dtype)
    width = width.to(pred_gc.dtype)
    r_hat = pred_quat / pred_quat.norm(dim=1, keepdim=True).clamp_min(NORM_FLOOR)
    dot = (quat * r_hat).sum(dim=1).abs()
    with torch.no_grad():
        a = (2.0 / np.pi) * torch.arccos(dot.clamp(0.0, 1.0))
        gc = success * (1.0 - torch.clamp(2.0 * (a + (width - pred_width).abs()), max=1.0))
    n = pred_gc.shape[0]
    l_succ = (success * (gc - pred_gc) ** 2).sum() / n
    l_neg = (negative * pred_gc ** 2).sum() / n
    l_config = (success * (1.0 - dot + (width - pred_width) ** 2)).sum() / n
    total = lambda_success * l_succ + lambda_negative * l_neg + lambda_config * l_config
    return {"loss": total, "success": l_succ, "negative": l_neg, "config": l_config}
