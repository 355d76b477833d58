"""Hands from their robot descriptions in the pipeline's stages (issue 23): the grasp tester's
pybullet trial and prefilter, the grasp table's collision mask and the tabletop label.

Always: a self-made URDF gripper (``test_gripper_model.toy_package``: a mesh palm, two box
fingers on prismatic joints, the second a ``<mimic>`` of the first with a 2 mm offset) grasps a
cube in pybullet, its mimic finger kept on its joint by the body's gear constraint. With
``../shared``: the Robotiq 2F-85 and the PAL description grasp the same cube, and a grasp deep
down a plate that the PAL box model accepts is out of the Robotiq's reach (its fingers are half
as long, and the linkage carries the open hand 13 mm further back for a thin grasp).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # bench/ helpers

from test_gripper_model import GRIPPERS, NO_ENV, needs_shared, toy_package, toy_spec

from homegrasp.schemas.config.grasp_test import GraspTestConfig
from homegrasp.schemas.gripper import GRIPPER_PRESETS, ROBOT_GRIPPER_PRESETS
from homegrasp.schemas.outcomes import Outcome
from homegrasp.stages.objects.grasp_sampling import collision_free_mask
from homegrasp.stages.objects.object_figures import gripper_segments
from homegrasp.stages.scenes import grasp_trial
from homegrasp.stages.scenes.grasp_testing import GraspTester
from homegrasp.stages.sim.gripper_collision import merge_obstacles, obstacle_from_hulls
from homegrasp.stages.sim.gripper_model import GripperModel
from homegrasp.stages.sim.gripper_sim import RobotGripperBody
from homegrasp.stages.sim.scene_model import PlacedObject, SettledScene
from homegrasp.stages.tabletop.tabletop_scenes import hand_collides, plane_obstacle

from scenes_fixtures import cube_object, table

TOP_DOWN = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])  # x = world x, z = world -z
EDGE = 0.04
TABLE_TOP = 0.7


def _rng() -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(23))


def _cube_scene(tmp: Path) -> SettledScene:
    cand = cube_object(tmp / "objects", "cube", EDGE)
    T = np.eye(4)
    T[:3, 3] = (0.0, 0.0, TABLE_TOP + EDGE / 2)
    cube = PlacedObject(instance=0, object_id="cube", urdf_path=cand.urdf_path, scale=1.0, T_world_obj=T,
                        hulls=cand.hulls, mass_kg=cand.mass_kg)
    return SettledScene(scene_id="cube", furniture=table(tmp / "table"), objects=(cube,))


def _top_grasp(z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = TOP_DOWN
    T[:3, 3] = (0.0, 0.0, z)
    return T


def _real(name: str) -> GripperModel:
    spec = ROBOT_GRIPPER_PRESETS[name].model_copy(update={"search_path": (str(GRIPPERS),)})
    return GripperModel.from_description(spec, environ=NO_ENV)


def test_self_made_hand_grasps_a_cube_with_its_mimic_finger(tmp_path):
    toy_package(tmp_path)
    hand = GripperModel.from_description(toy_spec(tmp_path), cache_dir=tmp_path / "cache", environ=NO_ENV)
    scene = _cube_scene(tmp_path)
    G = _top_grasp(TABLE_TOP + EDGE - 0.01)  # pads 5 cm long about the TCP: their tips 5 mm above the table
    tw = grasp_trial.load_trial_world(scene, hand, GraspTestConfig(), frozenset(), None)
    try:
        grip = tw.gripper
        assert isinstance(grip, RobotGripperBody)
        tw.world.restore_state(tw.start_state)
        grip.grip_for(EDGE)
        grip.teleport(G)
        np.testing.assert_allclose(grip.tcp_pose(), G, atol=1e-9)
        outcome, _ = grasp_trial.close(tw, tw.bodies[0], G, lambda T: False)
        assert outcome is None
        q0, q1, _, _ = grip.pad_states()
        assert hand.max_opening_m - q0 - q1 == pytest.approx(EDGE, abs=1.5e-3)  # the pads rest on the cube
        # pybullet ignores <mimic>: the gear constraint keeps finger_b at finger_a + 2 mm
        (qa, _), (qb, _) = tw.world.calls.joint_states(grip.body, [grip._joint_index[j] for j in
                                                                   ("finger_a_joint", "finger_b_joint")])
        assert qb - qa == pytest.approx(0.002, abs=2e-4) and qa > 0.01
    finally:
        tw.close()
    with GraspTester(scene, hand, GraspTestConfig(orientations=4)) as tester:
        # omega = 0: from above; 90 / 270 deg: from the sides (a cube); 180 deg: from below, through
        # the table and the cube, decided by the prefilter
        res = tester.test(0, G[None], np.array([EDGE]), _rng())
        assert list(res.outcomes[0]) == [Outcome.SUCCESS, Outcome.SUCCESS, Outcome.POSE_COLLIDES, Outcome.SUCCESS]
        assert res.counters["physics_trials"] == 3 and res.counters["prefiltered"] == 1
        # 2 cm lower the finger tips are inside the table from above (from the sides the pads reach 5 mm
        # below the TCP and stay clear of it)
        low = tester.test(0, _top_grasp(TABLE_TOP + 0.01)[None], np.array([EDGE]), _rng()).outcomes[0]
        assert low[0] == Outcome.POSE_COLLIDES and low[2] == Outcome.POSE_COLLIDES
        wide = tester.test(0, G[None], np.array([hand.max_opening_m + 0.01]), _rng()).outcomes[0]
        assert list(wide) == [Outcome.TOO_WIDE] * 4


@needs_shared
@pytest.mark.parametrize("name", ["robotiq-2f85", "pal-urdf"])
def test_real_hands_grasp_the_cube(tmp_path, name):
    hand = _real(name)
    scene = _cube_scene(tmp_path)
    G = _top_grasp(TABLE_TOP + EDGE / 2 + 0.01)
    with GraspTester(scene, hand, GraspTestConfig(orientations=2)) as tester:  # from above and from below
        res = tester.test(0, G[None], np.array([EDGE]), _rng())
        assert list(res.outcomes[0]) == [Outcome.SUCCESS, Outcome.POSE_COLLIDES], res
        assert res.counters["physics_trials"] == 1


@needs_shared
def test_a_deep_grasp_the_box_model_accepts_is_out_of_the_robotiqs_reach():
    """A 2 cm plate standing 12 cm tall, grasped across its thickness 8 cm below its top edge,
    from above: the PAL pads are 11 cm long (palm face 12 cm behind the TCP), so the box model
    straddles the plate collision-free; the Robotiq's base face is 4 cm behind its open TCP,
    which stands a further ~13 mm back for a 2 cm grasp (the linkage), so its base sits in the
    plate. 3 cm below the edge both reach it."""
    plate = np.array([[x, y, z] for x in (-0.01, 0.01) for y in (-0.1, 0.1) for z in (0.0, 0.12)])
    pal, robotiq = GripperModel.from_spec(GRIPPER_PRESETS["pal"]), _real("robotiq-2f85")
    masks = {}
    for depth in (0.08, 0.03):
        T = np.eye(4)
        T[:3, :3] = TOP_DOWN
        T[:3, 3] = (0.0, 0.0, 0.12 - depth)
        masks[depth] = [int(collision_free_mask(T[None], g, [plate], 12, np.array([0.02]))[0]) for g in (pal, robotiq)]
    along = 1 << 0  # omega = 0: from above, the pads' width along the plate (180 deg comes from below)
    assert masks[0.08][0] & along == along and masks[0.08][1] & along == 0
    assert masks[0.03][0] & along == along and masks[0.03][1] & along == along
    # the tabletop label's test (plane + object, open hand placed for the width) says the same
    poses = _top_grasp(0.04)[None, None]  # (1 grasp, 1 orientation, 4, 4)
    obstacle = merge_obstacles(obstacle_from_hulls([plate]), plane_obstacle())
    assert not hand_collides(pal, poses, np.array([0.02]), obstacle)[0, 0]
    assert hand_collides(robotiq, poses, np.array([0.02]), obstacle)[0, 0]


@needs_shared
def test_robotiq_open_hand_stands_back_for_a_thin_grasp_and_its_envelope():
    hand = _real("robotiq-2f85")
    T = hand.T_tcp_open(np.array([hand.max_opening_m, 0.04, 0.01]))
    # a pure translation back along the approach axis by the TCP's travel (tcp_depth_m)
    assert np.allclose(T[:, :3, :3], np.eye(3)) and np.allclose(T[:, :2, 3], 0.0, atol=1e-9)
    assert T[:, 2, 3] == pytest.approx([-hand.tcp_depth_m(w) for w in (hand.max_opening_m, 0.04, 0.01)], abs=2e-5)
    env = hand.box_envelope()
    assert env.max_opening_m == hand.max_opening_m and 0.01 < env.finger_thickness_m < 0.04  # the fingertip link
    assert 0.015 < env.finger_width_m < 0.03 and env.tcp_offset_m > 0.03
    assert GripperModel.from_spec(GRIPPER_PRESETS["pal"]).box_envelope() is GRIPPER_PRESETS["pal"]


def test_preview_draws_the_hands_pieces_closed_on_the_grasp(tmp_path):
    """``objects preview`` draws a description's hand as the outline of its convex pieces at the
    grasp's width (no triangulation diagonals), in the object frame."""
    toy_package(tmp_path)
    hand = GripperModel.from_description(toy_spec(tmp_path), cache_dir=tmp_path / "cache", environ=NO_ENV)
    T = _top_grasp(0.1)
    segs = gripper_segments(hand, T, 0.03)
    assert segs.shape == (36, 2, 3)  # three boxes (a mesh palm, two box pads): 12 edges each
    pads = [v @ T[:3, :3].T + T[:3, 3] for v, ln in zip(hand.pieces(0.03), hand.piece_links) if ln in hand.pad_links]
    inner = sorted(abs(p[:, 0]).min() for p in pads)
    assert inner == pytest.approx([0.015, 0.015], abs=1e-9)  # pads closed to 3 cm about the TCP
    ends = segs.reshape(-1, 3)
    assert np.isclose(np.abs(ends[:, 0]), 0.015).sum() >= 8 and np.all(ends[:, 2] <= 0.1 + 0.055 + 1e-9)
