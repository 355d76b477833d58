"""The depth collision check of grasp proposals (stages/evaluation/proposers/depth_collision.py) on an
analytic depth image: a camera looking straight down at a table with an L-shaped block on it."""

from __future__ import annotations

import numpy as np
import pytest

from homegrasp.schemas.conventions import intrinsic_matrix
from homegrasp.schemas.gripper import GRIPPER_PRESETS
from homegrasp.stages.evaluation.proposers.base import GraspProposal, Observation, load_proposer
from homegrasp.stages.evaluation.proposers.depth_collision import collision_free, hand_samples, occupied_samples

PAL = GRIPPER_PRESETS["pal"]
K = intrinsic_matrix(500.0, 500.0, 320.0, 240.0)
TABLE_M = 1.0   # depth of the table (camera looking straight down, z forward)
TOP_M = 0.95    # depth of the block's top: 5 cm tall


def _block_depth() -> np.ndarray:
    """(480, 640) depth: the table at 1 m, and an L-shaped block 5 cm tall whose bar is 4 cm wide
    along the camera's x (u) and 18 cm long along y (v), with a tab on its +x side at y in [-9, -5] cm
    (pixels from the camera frame: u = 500 x / z + 320, v = 500 y / z + 240 at the top's depth)."""
    depth = np.full((480, 640), TABLE_M, dtype=np.float32)
    v, u = np.mgrid[0:480, 0:640]
    x, y = (u - 320) / 500.0 * TOP_M, (v - 240) / 500.0 * TOP_M
    bar = (np.abs(x) <= 0.02) & (np.abs(y) <= 0.09)
    tab = (x > 0.02) & (x <= 0.07) & (y >= -0.09) & (y <= -0.05)
    depth[bar | tab] = TOP_M
    return depth


def _pose(x: float, y: float, z: float, yaw_deg: float = 0.0) -> np.ndarray:
    """TCP pose in the camera frame: approach along the camera's +z (straight down onto the table),
    closing axis turned by ``yaw_deg`` from the camera's x towards its y."""
    a = np.deg2rad(yaw_deg)
    T = np.eye(4)
    T[:3, 0] = [np.cos(a), np.sin(a), 0.0]
    T[:3, 1] = [-np.sin(a), np.cos(a), 0.0]
    T[:3, 2] = [0.0, 0.0, 1.0]
    T[:3, 3] = [x, y, z]
    return T


def _occupied(T: np.ndarray, thickness_m: float = 0.03) -> int:
    return occupied_samples(_block_depth(), K, T, hand_samples(PAL), thickness_m=thickness_m)


def test_the_hand_fills_its_boxes_and_the_approach():
    s = hand_samples(PAL, approach_m=0.05, spacing_m=0.005)
    # fingers open at 8 cm: pads from |x| = 4 to 5 cm; tips 1 cm beyond the TCP; the palm (11 cm wide)
    # and the approach reach back to the palm's back face plus 5 cm
    pads = s[s[:, 2] > -PAL.tcp_offset_m + 0.05 + 1e-9]   # in front of where the palm's approach sweep ends
    assert np.abs(pads[:, 0]).min() == pytest.approx(0.04) and np.abs(pads[:, 0]).max() == pytest.approx(0.05)
    assert np.abs(s[:, 0]).max() == pytest.approx(0.5 * PAL.palm_size_m[0])
    assert s[:, 2].max() == pytest.approx(PAL.tip_beyond_tcp_m)
    assert s[:, 2].min() == pytest.approx(-PAL.tcp_offset_m - PAL.palm_size_m[2] - 0.05)
    between = (np.abs(s[:, 0]) < 0.04 - 1e-9) & (s[:, 2] > -PAL.tcp_offset_m + 1e-9)
    assert not between.any()   # the closing region between the open pads is not the hand


def test_a_top_grasp_across_the_narrow_bar_is_free_and_across_the_long_side_collides():
    # TCP 1 cm below the top: the pads (4 cm from the TCP) clear the 4 cm bar along x ...
    assert _occupied(_pose(0.0, 0.03, TOP_M + 0.01)) == 0
    # ... but turned by 90° they land on the 18 cm long side (frames: x is u, y is v)
    assert _occupied(_pose(0.0, 0.03, TOP_M + 0.01, yaw_deg=90.0)) > 0
    # the tab is on the +x side at y < 0 only: there the +x pad lands on it, at the mirrored y it is free
    assert _occupied(_pose(0.0, -0.07, TOP_M + 0.01)) > 0
    assert _occupied(_pose(0.0, 0.07, TOP_M + 0.01)) == 0


def test_the_table_counts_as_solid_only_just_below_its_surface():
    beside = 0.15   # clear of the block along x
    assert _occupied(_pose(beside, 0.0, TABLE_M - 0.03)) == 0          # tips 2 cm above the table
    assert _occupied(_pose(beside, 0.0, TABLE_M + 0.005)) > 0          # tips 1.5 cm into it
    # far behind a surface (deeper than the assumed thickness) space is unknown and counts as free:
    # the same pose with a thickness of 1 cm sees only the samples within 1 cm below the surface
    assert _occupied(_pose(beside, 0.0, TABLE_M + 0.005), thickness_m=0.01) < _occupied(_pose(beside, 0.0, TABLE_M + 0.005))


def test_depth_noise_on_a_surface_the_pads_just_clear_is_not_a_collision():
    # tips exactly at the table: within the 5 mm margin
    assert _occupied(_pose(0.15, 0.0, TABLE_M - PAL.tip_beyond_tcp_m)) == 0


def test_collision_free_keeps_the_order_and_stops_at_the_limit():
    props = [GraspProposal(T_cam_grasp=_pose(0.0, 0.03, TOP_M + 0.01, yaw), width_m=0.04, quality=q)
             for yaw, q in ((90.0, 0.9), (0.0, 0.8), (90.0, 0.7), (0.0, 0.6), (0.0, 0.5))]
    kept = collision_free(props, _block_depth(), K, PAL)
    assert [p.quality for p in kept] == [0.8, 0.6, 0.5]
    assert [p.quality for p in collision_free(props, _block_depth(), K, PAL, limit=2)] == [0.8, 0.6]


def test_antipodal_depth_with_the_check_proposes_only_free_hands():
    # the bar with a neighbour 2.5 cm beside it: antipodal-depth's own test looks at the pads' columns
    # right beside the bar (clearance + pad thickness), the real hand opens to 8 cm and lands on it
    depth = _block_depth()
    v, u = np.mgrid[0:480, 0:640]
    x, y = (u - 320) / 500.0 * TOP_M, (v - 240) / 500.0 * TOP_M
    depth[(x >= 0.045) & (x <= 0.08) & (np.abs(y) <= 0.09)] = TOP_M
    obs = Observation(depth=depth, K=K, gripper=PAL)
    samples = hand_samples(PAL)
    opts = {"guided": False, "n_seeds": 300}
    plain = load_proposer("antipodal-depth", opts).propose(obs, np.random.default_rng(0))
    checked = load_proposer("antipodal-depth", {**opts, "depth_check": True}).propose(obs, np.random.default_rng(0))
    hits = [occupied_samples(depth, K, p.T_cam_grasp, samples) for p in plain]
    assert len(plain) < 50 and max(hits) > 0      # without the check some hands land on the neighbour
    assert all(occupied_samples(depth, K, p.T_cam_grasp, samples) == 0 for p in checked)
    # the same candidates, the colliding ones dropped, in the same order
    assert [p.quality for p in checked] == [p.quality for p, h in zip(plain, hits) if h == 0]
