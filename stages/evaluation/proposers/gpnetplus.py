"""The ``gpnetplus`` proposer: GP-net+ output maps of a network -> grasp proposals (thesis §5.3).

The network is either an NPZ checkpoint of ``training.gpnetplus_model`` (``checkpoint=``) or any
module given as ``model="package.module:factory"`` (or ``file.py:factory``; default factory
``make_model``) whose forward maps a (B, 3, H, W) float jet
image in [0, 1] to (gc, quat, width) maps: grasp confidence (B, H, W), R_cam_grasp quaternion
wxyz (B, 4, H, W) and relative width ν = w / w_max (B, H, W) — the GP-net+ outputs.

Maps to proposals (``proposals_from_maps``): pixels with depth inside ``depth_range`` (the range the
jet input encodes: nearer or farther pixels all have the colour of its end, carry no depth for the
network, and have no label in training; a network left them free and scored the constant far floor
at the top of sim-tabletop images highest) and ĝc ≥ ``threshold`` (the
acceptance threshold γ, 0.29 in the thesis, §5.5.1) that are the maximum of their
``nms_px`` × ``nms_px`` window (non-maximum suppression), best ``max_proposals`` first. A pixel is
the visible contact (as in the training labels, Algorithm 5.3): its de-projected point p, the
closing axis x of the predicted rotation and the width w = ν w_max put the TCP at p + (w/2) x, x
pointing from the visible contact to the hidden one as in the labels (``training.views.visible_first``);
a predicted x that would put the hidden contact p + w x nearer the camera than p is read as the same
grasp turned 180° about its approach axis. With ``guided`` the confidence of non-object pixels is set to 0 (the thesis gave GP-net this
grasp guiding, not GP-net+). With ``depth_check`` every decoded peak whose hand or approach would
run into the observed depth is dropped before the best ``max_proposals`` are kept
(``depth_collision.collision_free``: what a robot's planner does with the sensor's point cloud; off by
default, as the thesis's simulated runs had no such check).
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import maximum_filter

from homegrasp.schemas.conventions import deproject, quat_to_matrix
from homegrasp.schemas.outcomes import SEG_FIRST_OBJECT
from homegrasp.training.colormap import depth_to_jet
from homegrasp.training.gpnetplus_model import load_checkpoint, predict_maps

from .base import GraspProposal, Observation, ProposerError, resolve_attribute
from .depth_collision import THICKNESS_M, collision_free


def proposals_from_maps(gc: np.ndarray, quat: np.ndarray, width: np.ndarray, depth: np.ndarray, K: np.ndarray,
                        max_opening_m: float, threshold: float, nms_px: int, max_proposals: int | None,
                        depth_range: tuple[float, float] | None = None) -> list[GraspProposal]:
    """gc (H, W), quat (4, H, W) wxyz R_cam_grasp, width (H, W) ν, depth (H, W) m (0 invalid), K (3, 3)
    -> proposals (camera frame), best first (ties: row-major pixel order); ``max_proposals`` None: every peak.
    Only pixels with valid depth are candidates, with ``depth_range`` (m) only those inside it."""
    valid = depth > 0
    if depth_range is not None:
        valid &= (depth >= depth_range[0]) & (depth <= depth_range[1])
    gc = np.where(valid, np.nan_to_num(np.asarray(gc, dtype=np.float64)), 0.0)
    peaks = (gc >= threshold) & (gc == maximum_filter(gc, size=nms_px, mode="constant"))
    v, u = np.nonzero(peaks)
    order = np.argsort(-gc[v, u], kind="stable")[:max_proposals]
    v, u = v[order], u[order]
    if not len(v):
        return []
    p = deproject(np.stack([u, v], axis=-1), depth[v, u].astype(np.float64), K)     # (n, 3) visible contacts
    R = quat_to_matrix(np.moveaxis(quat[:, v, u], 0, -1))                          # (n, 3, 3)
    w = np.clip(width[v, u], 0.0, 1.0) * max_opening_m
    # the training labels' x points from the visible contact to the hidden one (``training.views.visible_first``):
    # where the predicted x would put the hidden contact nearer the camera than the pixel's, the same grasp
    # turned 180° about its approach axis (x, y -> -x, -y) is meant
    back = 2.0 * np.einsum("ij,ij->i", R[:, :, 0], p) + w < 0
    R[back] = R[back] @ np.diag([-1.0, -1.0, 1.0])
    tcp = p + (0.5 * w)[:, None] * R[:, :, 0]
    out = []
    for i in range(len(v)):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R[i], tcp[i]
        out.append(GraspProposal(T_cam_grasp=T, width_m=float(w[i]), quality=float(gc[v[i], u[i]])))
    return out


class GPNetPlusProposer:
    uses_simulator = False
    # part of the trials' fingerprint (``base.proposer_salt``): 2 = only pixels inside depth_range are decoded
    version = 2

    def __init__(self, checkpoint: str | None = None, model: str | None = None, threshold: float = 0.29,
                 nms_px: int = 11, max_proposals: int = 50, depth_range: tuple[float, float] = (0.2, 1.5),
                 guided: bool = False, depth_check: bool = False,
                 depth_check_thickness_m: float = THICKNESS_M):
        if (checkpoint is None) == (model is None):
            raise ProposerError("gpnetplus needs exactly one of checkpoint=<file.npz> or model=<module:factory>")
        if checkpoint is not None:
            self.net = load_checkpoint(checkpoint)
        else:
            assert model is not None
            factory, _ = resolve_attribute(model, "make_model")
            self.net = factory()
        self.threshold, self.nms_px, self.max_proposals = float(threshold), int(nms_px), int(max_proposals)
        self.depth_range = (float(depth_range[0]), float(depth_range[1]))
        self.guided = bool(guided)
        self.depth_check, self.depth_check_thickness_m = bool(depth_check), float(depth_check_thickness_m)
        self.uses_segmentation = self.guided

    def propose(self, obs: Observation, rng: np.random.Generator) -> list[GraspProposal]:
        gc, quat, width = predict_maps(self.net, depth_to_jet(obs.depth, self.depth_range, channels_first=True))
        if self.guided:
            if obs.segmentation is None:
                raise ValueError("gpnetplus with guided=True needs the segmentation")
            gc = np.where(obs.segmentation >= SEG_FIRST_OBJECT, gc, 0.0)
        # with the check every peak is decoded, and the best max_proposals collision-free ones are kept
        peaks = proposals_from_maps(gc, quat, width, obs.depth, obs.K, obs.gripper.max_opening_m, self.threshold,
                                    self.nms_px, None if self.depth_check else self.max_proposals, self.depth_range)
        if self.depth_check:
            peaks = collision_free(peaks, obs.depth, obs.K, obs.gripper, self.max_proposals,
                                   thickness_m=self.depth_check_thickness_m)
        return peaks
