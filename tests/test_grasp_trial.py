"""One grasp trial in its phases (``stages/scenes/grasp_trial.py``) on an asymmetric mesh.

The pybullet duck (V-HACD pieces, prepared by the real ``objects.prepare``: its principal-axes
frame is 35.6° off the mesh frame), scaled 0.7 so it fits the PAL jaws, resting on a table
(and, for the retreat rule, under a board 0.9 m above the floor: one furniture body with the
table). Each phase is run on its own and
checked against its contract; composed by hand they give what ``run_trial`` gives, step for
step and bit for bit.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # bench/ helpers

from bench.grasp_scenes import box_furniture
from homegrasp.object_sets import write_set_manifests
from homegrasp.schemas.config import load_config
from homegrasp.schemas.config.grasp_test import GraspTestConfig
from homegrasp.schemas.gripper import GRIPPER_PRESETS
from homegrasp.schemas.outcomes import Outcome
from homegrasp.stages.scenes import grasp_trial
from homegrasp.stages.scenes.grasp_trial import TrialWorld, load_trial_world
from homegrasp.stages.sim.physics import PhysicsWorld
from homegrasp.stages.sim.scene_model import PlacedObject, SettledScene

from asym_objects import candidates
from stage_runs import run_stages_for_test

PAL = GRIPPER_PRESETS["pal"]
SCALE = 0.7
TOP_DOWN = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])  # x = world x, z = world -z
BOARD_BOTTOM_Z = 0.90


def _free(_T: np.ndarray) -> bool:
    return False


def _blocked(_T: np.ndarray) -> bool:
    return True


@pytest.fixture(scope="module")
def duck_scenes(tmp_path_factory) -> dict[str, SettledScene]:
    """{"table": the duck at rest on the table, "board": the same with a board above it}."""
    tmp = tmp_path_factory.mktemp("grasp_trial")
    sets = write_set_manifests(tmp / "sets", {"duck": {
        "name": "duck", "source": {"kind": "pybullet_data", "files": {"duck": "duck_vhacd.urdf"}},
        "mass": {"rule": "density", "density": 400.0}, "split": {"rule": "explicit", "train": ["duck"]}}})
    # the duck's shipped V-HACD pieces, as the phases were designed on (hull refinement has tests of its own)
    config = load_config("tiny", overrides={"objects": {"sets": sets, "max_per_set": None, "coacd_refine": []}})
    report = run_stages_for_test(tmp / "root", config, stages=["objects.prepare"], cache_dir=tmp / "cache")
    assert report.failed == 0, report
    cand = candidates(tmp / "root")["duck--duck"]
    furniture = box_furniture(tmp / "table", "table", np.array([[0.8, 0.6, 0.7]]), np.array([[0.0, 0.0, 0.35]]))
    with_board = box_furniture(tmp / "board", "table_and_board", np.array([[0.8, 0.6, 0.7], [0.8, 0.6, 0.02]]),
                               np.array([[0.0, 0.0, 0.35], [0.0, 0.0, BOARD_BOTTOM_Z + 0.01]]))
    hulls = tuple(h * SCALE for h in cand.hulls)
    T = np.eye(4)
    T[:2, :2] = [[np.cos(0.3), -np.sin(0.3)], [np.sin(0.3), np.cos(0.3)]]
    T[2, 3] = 0.702 - min(h[:, 2].min() for h in hulls)
    with PhysicsWorld() as w:  # released just above the table top, at rest after 1 s
        w.load_floor()
        w.load_urdf(furniture.urdf_path, fixed=True)
        body = w.load_object(cand.urdf_path, T, SCALE)
        w.step(w.steps_for(1.0))
        T = w.pose(body)
    duck = PlacedObject(instance=0, object_id=cand.object_id, urdf_path=cand.urdf_path, scale=SCALE, T_world_obj=T,
                        hulls=hulls, mass_kg=cand.mass_kg * SCALE**3)
    return {"table": SettledScene(scene_id="duck", furniture=furniture, objects=(duck,)),
            "board": SettledScene(scene_id="duck-board", furniture=with_board, objects=(duck,))}


def _world(scene: SettledScene, reference: bool) -> TrialWorld:
    return load_trial_world(scene, PAL, GraspTestConfig(reference_mode=reference), frozenset(), None)


def _top_grasp(tw: TrialWorld, z: float | None = None, dx: float = 0.0) -> np.ndarray:
    """Top-down grasp above the duck's centre of mass (closing along world x), TCP at ``z``
    (default: the centre of mass) and shifted by ``dx`` along x (m)."""
    com = tw.world.pose(tw.bodies[0])[:3, 3]
    T = np.eye(4)
    T[:3, :3] = TOP_DOWN
    T[:3, 3] = com[0] + dx, com[1], com[2] if z is None else z
    return T


def _duck_z(tw: TrialWorld) -> float:
    return float(tw.world.pose(tw.bodies[0])[2, 3])


@pytest.mark.parametrize("reference", [False, True])
def test_each_phase_on_the_duck_and_their_composition(duck_scenes, reference):
    tw = _world(duck_scenes["table"], reference)
    try:
        cfg, steps, duck = tw.cfg, tw.steps, tw.bodies[0]
        G = _top_grasp(tw)
        tw.world.restore_state(tw.start_state)
        if reference:  # approach: from 5 cm back along +z to the grasp pose, nothing hit
            label, n = grasp_trial.approach(tw, G)
            assert (label, n) == (None, steps.approach)
            np.testing.assert_allclose(tw.gripper.tcp_pose()[:3, 3], G[:3, 3], atol=1e-3)
        else:
            tw.gripper.teleport(G)
        z_rest = _duck_z(tw)
        outcome, n_close = grasp_trial.close(tw, duck, G, _free)
        assert outcome is None
        q0, q1, _, _ = tw.gripper.pad_states()
        opening = PAL.max_opening_m - q0 - q1
        assert cfg.closed_opening_m < opening < PAL.max_opening_m  # the pads rest on the duck
        if reference:
            assert n_close == steps.close  # the reference design closes for the full time
        else:
            assert n_close < steps.close  # the pads stalled on the duck
        z0 = _duck_z(tw)
        assert abs(z0 - z_rest) < 2e-3
        outcome, n_lift = grasp_trial.lift(tw, duck, G, watch=True)
        assert (outcome, n_lift) == (None, steps.lift)
        assert _duck_z(tw) - z0 == pytest.approx(cfg.lift_distance_m, abs=2e-3)  # it came along
        assert grasp_trial.hold(tw) == steps.hold
        assert _duck_z(tw) - z0 == pytest.approx(cfg.lift_distance_m, abs=2e-3)  # and stayed
        assert grasp_trial.judge(tw, duck, z0) == Outcome.SUCCESS
        by_hand = tw.world.pose(duck)
        approach_steps = steps.approach if reference else 0
        code, n = grasp_trial.run_trial(tw, duck, G, _free)
        assert (code, n) == (Outcome.SUCCESS, approach_steps + n_close + n_lift + steps.hold)
        assert np.array_equal(tw.world.pose(duck), by_hand)  # the same steps from the same state
    finally:
        tw.close()


def test_close_on_nothing_ends_at_once_unless_the_lift_path_is_blocked(duck_scenes):
    tw = _world(duck_scenes["table"], reference=False)
    try:
        G = _top_grasp(tw, z=0.80)  # the pads close in the air above the duck
        tw.world.restore_state(tw.start_state)
        tw.gripper.teleport(G)
        empty = grasp_trial.close(tw, tw.bodies[0], G, _free)
        tw.world.restore_state(tw.start_state)
        tw.gripper.teleport(G)
        blocked = grasp_trial.close(tw, tw.bodies[0], G, _blocked)
        assert empty[0] == Outcome.FAILED_TO_GRASP and blocked[0] is None  # the lift decides then
        assert empty[1] == blocked[1] < tw.steps.close
        assert grasp_trial.run_trial(tw, tw.bodies[0], G, _free) == empty
        code, n = grasp_trial.run_trial(tw, tw.bodies[0], G, _blocked)
        assert code == Outcome.FAILED_TO_GRASP and n == blocked[1] + tw.steps.lift + tw.steps.hold
    finally:
        tw.close()


def test_a_pad_inside_the_duck_is_a_pose_collision(duck_scenes):
    tw = _world(duck_scenes["table"], reference=True)
    try:
        G = _top_grasp(tw, dx=0.03)  # the left pad (x from -0.05 to -0.04 of the TCP) 1-2 cm left of the COM
        tw.world.restore_state(tw.start_state)
        tw.gripper.teleport(G)
        tw.world.calls.detect_collisions()
        assert tw.bodies[0] in tw.penetrated_by(tw.gripper.body)
        tw.world.restore_state(tw.start_state)
        assert grasp_trial.approach(tw, G) == (Outcome.POSE_COLLIDES, tw.steps.approach)
        code, n = grasp_trial.run_trial(tw, tw.bodies[0], G, _free)
        assert (code, n) == (Outcome.POSE_COLLIDES, sum((tw.steps.approach, tw.steps.close, tw.steps.lift,
                                                         tw.steps.hold)))
    finally:
        tw.close()


@pytest.mark.parametrize("reference", [False, True])
def test_lifting_the_duck_into_the_board_is_a_retreat_collision(duck_scenes, reference):
    tw = _world(duck_scenes["board"], reference)
    try:
        # The palm's top is 0.16 m above the TCP: ~2 cm below the board, it meets it in the lift.
        G = _top_grasp(tw)
        assert 0.0 < BOARD_BOTTOM_Z - (G[2, 3] + 0.16) < tw.cfg.lift_distance_m
        tw.world.restore_state(tw.start_state)
        tw.gripper.teleport(G)
        assert grasp_trial.close(tw, tw.bodies[0], G, _free)[0] is None
        outcome, n = grasp_trial.lift(tw, tw.bodies[0], G, watch=True)
        assert outcome == Outcome.RETREAT_COLLIDES
        if reference:
            assert n == tw.steps.lift  # the reference design lifts to the end and keeps the first hit
        else:
            assert n < tw.steps.lift  # the fast design stops at the hit
        tw.world.restore_state(tw.start_state)
        tw.gripper.teleport(G)
        grasp_trial.close(tw, tw.bodies[0], G, _free)
        assert grasp_trial.lift(tw, tw.bodies[0], G, watch=False) == (None, tw.steps.lift)  # unwatched: no rule
    finally:
        tw.close()
