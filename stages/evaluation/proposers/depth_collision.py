"""Collision check of grasp proposals against the observed depth alone (no simulator, no scene model).

What a robot does before it executes a proposal (the thesis's real-robot runs planned every grasp
against an OctoMap of the sensor's point cloud, §5.4.3): the hand must not run into what the camera
sees. The hand is the trial's (SPEC §5): the palm and both fingers open at the maximum opening
(``GripperSpec.boxes()``) at the grasp pose (step 1, ``pose_collides``), and the volume they sweep on
the linear approach from the pre-grasp pose ``approach_m`` back along the grasp's -z (step 2,
``approach_collides``): each box stretched along z by ``approach_m``, filled with samples
``spacing_m`` apart.

One view says little about what lies behind a surface. A sample counts as occupied when it lies
behind the surface the depth image shows at its pixel by more than ``margin_m`` (the noise model
quantises depth to 1 cm, SPEC §4 step 5, so a surface scatters by about ±5 mm) and by less than
``thickness_m`` (objects are assumed that deep behind their visible side; farther behind, in the
shadow of an object, space counts as free, or no finger could reach behind anything). A sample in
front of the surface was seen through by the camera and is free; a pixel without depth is free. A
proposal collides when more than ``max_points`` of its samples are occupied.

Frames: camera (OpenCV: x right, y down, z forward), metres; grasp poses ``T_cam_grasp`` are TCP
poses (x closing axis, z approach), as ``GraspProposal`` holds them.
"""

from __future__ import annotations

import numpy as np

from homegrasp.schemas.conventions import project
from homegrasp.schemas.gripper import GripperSpec
from homegrasp.schemas.tolerances import IN_FRONT_M

from .base import GraspProposal

# Defaults of the check (see the module docstring)
APPROACH_M = 0.05    # pre-grasp distance of the trials (SPEC §5 step 2)
MARGIN_M = 0.005     # half the noise model's 1 cm depth quantum (SPEC §4 step 5)
THICKNESS_M = 0.03   # how deep an object is assumed to reach behind the surface the camera sees
SPACING_M = 0.005    # sample spacing inside the hand's boxes


def hand_samples(gripper: GripperSpec, approach_m: float = APPROACH_M, spacing_m: float = SPACING_M) -> np.ndarray:
    """(k, 3) points (TCP frame, m) filling the palm and both fingers open at the maximum opening, each
    box stretched back along -z by ``approach_m`` (the volume the approach sweeps), on a grid at most
    ``spacing_m`` apart that includes the boxes' faces."""
    out = []
    for box in gripper.boxes():
        c, half = np.asarray(box.center, dtype=np.float64), 0.5 * np.asarray(box.size, dtype=np.float64)
        lo, hi = c - half, c + half
        lo[2] -= approach_m
        axes = [np.linspace(a, b, int(np.ceil((b - a) / spacing_m)) + 1) for a, b in zip(lo, hi)]
        out.append(np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3))
    return np.concatenate(out)


def occupied_samples(depth: np.ndarray, K: np.ndarray, T_cam_grasp: np.ndarray, samples: np.ndarray,
                     margin_m: float = MARGIN_M, thickness_m: float = THICKNESS_M) -> int:
    """How many of the hand's ``samples`` (k, 3) (TCP frame) at the pose ``T_cam_grasp`` (4, 4) lie behind
    the surface the (H, W) depth image (m, 0 = invalid) shows at their pixel by more than ``margin_m``
    and less than ``thickness_m``: inside a seen object (or the support), as far as one view can tell."""
    p = samples @ T_cam_grasp[:3, :3].T + T_cam_grasp[:3, 3]
    z = p[:, 2]
    front = z > IN_FRONT_M
    h, w = depth.shape
    uv = np.full((len(p), 2), -1, dtype=np.int64)
    uv[front] = np.rint(project(p[front], K)).astype(np.int64)
    u, v = uv[:, 0], uv[:, 1]
    seen = front & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    d = np.zeros(len(p))
    d[seen] = depth[v[seen], u[seen]]
    behind = z - d
    return int(np.count_nonzero(seen & (d > 0) & (behind > margin_m) & (behind < thickness_m)))


def collision_free(proposals: list[GraspProposal], depth: np.ndarray, K: np.ndarray, gripper: GripperSpec,
                   limit: int | None = None, approach_m: float = APPROACH_M, margin_m: float = MARGIN_M,
                   thickness_m: float = THICKNESS_M, max_points: int = 0) -> list[GraspProposal]:
    """The proposals (order kept) whose hand and approach put at most ``max_points`` samples inside what the
    depth image shows (``occupied_samples``); with ``limit`` only the first ``limit`` of them (the rest are
    not tested)."""
    samples = hand_samples(gripper, approach_m)
    out: list[GraspProposal] = []
    for p in proposals:
        if limit is not None and len(out) >= limit:
            break
        if occupied_samples(depth, K, np.asarray(p.T_cam_grasp, dtype=np.float64), samples, margin_m,
                            thickness_m) <= max_points:
            out.append(p)
    return out
