"""Scene drop (Alg. 5.1) and the physics wrapper, in real pybullet."""

from __future__ import annotations

import numpy as np
import pytest

from homegrasp.schemas.config import load_config
from homegrasp.schemas.config.scenes import DropConfig
from homegrasp.stages.scenes.scene_drop import (
    CandidateObject,
    DropWorld,
    drop_objects,
    drop_pose,
    number_of_objects,
    removal_reason,
    world_points,
)
from homegrasp.stages.sim.physics import PhysicsWorld

import scenes_fixtures as F


@pytest.fixture
def drop_cfg() -> DropConfig:
    return load_config("tiny").scenes.drop


def _drop(tmp_path, cfg, seed, candidates=None, top=None, lambda_o=6.0):
    fm = F.table(tmp_path)
    top = top or F.TableTop()
    candidates = candidates or [F.cube_object(tmp_path, "c5", 0.05), F.cube_object(tmp_path, "c4", 0.04)]
    with DropWorld(fm, cfg) as dw:
        return drop_objects(dw, "s", fm, lambda_o, candidates, top.sample_position, top.contains, cfg,
                            np.random.default_rng(seed))


def test_friction_is_set_and_read_back():
    with PhysicsWorld() as world:
        world.load_floor()
        T = np.eye(4)
        T[2, 3] = 0.5
        import pybullet_data
        body = world.load_object(f"{pybullet_data.getDataPath()}/cube_small.urdf", T, 1.0, 0.7, 0.002, 0.003)
        assert world.friction(body) == pytest.approx((0.7, 0.002, 0.003))
        big = world.load_object(f"{pybullet_data.getDataPath()}/cube_small.urdf", T, 1.2)
        m1, i1 = world.client.getDynamicsInfo(body, -1)[0], world.client.getDynamicsInfo(body, -1)[2]
        m2, i2 = world.client.getDynamicsInfo(big, -1)[0], world.client.getDynamicsInfo(big, -1)[2]
        assert m2 == pytest.approx(m1 * 1.2**3) and i2 == pytest.approx([v * 1.2**5 for v in i1])
        assert world.friction(big) == pytest.approx((1.0, 0.001, 0.001))
        world.remove_body(big)
        with world.saved_state():
            world.step(world.steps_for(0.5))
            assert world.pose(body)[2, 3] < 0.1
        assert world.pose(body)[2, 3] == pytest.approx(0.5)  # restored, and the state was freed
        assert world.saved_state_count == 0


def test_drop_is_deterministic_and_objects_rest_on_the_table(tmp_path, drop_cfg):
    a = _drop(tmp_path, drop_cfg, 3)
    b = _drop(tmp_path, drop_cfg, 3)
    c = _drop(tmp_path, drop_cfg, 4)
    assert a.n_requested >= 1 and len(a.scene.objects) >= 1
    pa = np.stack([o.T_world_obj for o in a.scene.objects])
    pb = np.stack([o.T_world_obj for o in b.scene.objects])
    assert np.array_equal(pa, pb)
    assert [o.object_id for o in a.scene.objects] == [o.object_id for o in b.scene.objects]
    assert [o.scale for o in a.scene.objects] != [o.scale for o in c.scene.objects]
    for o in a.scene.objects:
        assert 0.8 <= o.scale <= 1.2
        lowest = (o.hulls[0] @ o.T_world_obj[:3, :3].T + o.T_world_obj[:3, 3])[:, 2].min()
        assert lowest == pytest.approx(F.TABLE_SIZE[2], abs=0.005)
    assert len(a.scene.objects) + len(a.removals) == a.n_attempts


def test_number_of_objects_is_clipped(drop_cfg):
    rng = np.random.default_rng(0)
    assert number_of_objects(0.0, drop_cfg, rng) == 1
    assert number_of_objects(1e4, drop_cfg, rng) == 100


def test_drop_pose_puts_lowest_point_at_clearance():
    hull = F.box_vertices((0.1, 0.05, 0.02))
    R = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    T = drop_pose((hull,), R, np.array([0.1, 0.2, 0.7]), 0.01)
    pts = hull @ T[:3, :3].T + T[:3, 3]
    assert pts[:, 2].min() == pytest.approx(0.71)
    assert T[:2, 3] == pytest.approx([0.1, 0.2])


def test_objects_that_fall_off_or_overhang_are_removed(tmp_path, drop_cfg):
    # Positions sampled well beyond the table edge: every object falls to the floor.
    class OffTable(F.TableTop):
        def sample_position(self, rng):
            return 0, np.array([0.45 + rng.uniform(0.0, 0.05), 0.0, self.height])

    r = _drop(tmp_path, drop_cfg, 0, top=OffTable(), lambda_o=3.0)
    assert not r.scene.objects
    assert r.removals and {x.reason for x in r.removals} <= {"left_workspace", "overhangs"}
    assert "left_workspace" in {x.reason for x in r.removals}

    # A cube whose centre lands on the table near the edge but whose footprint sticks out.
    class NearEdge(F.TableTop):
        def sample_position(self, rng):
            return 0, np.array([0.37, 0.0, self.height])

    big = [F.cube_object(tmp_path, "c12", 0.12)]
    cfg = drop_cfg.model_copy(update={"upright_probability": 1.0})
    r = _drop(tmp_path, cfg, 0, candidates=big, top=NearEdge(), lambda_o=1.0)
    assert [x.reason for x in r.removals][:1] == ["overhangs"]


def test_moving_and_load_failure_are_recorded(tmp_path, drop_cfg):
    broken = tmp_path / "broken.urdf"
    broken.write_text("<robot name='x'><link name='a'>")
    bad = CandidateObject(object_id="broken", urdf_path=broken, hulls=(F.box_vertices((0.05,) * 3),), mass_kg=0.1)
    r = _drop(tmp_path, drop_cfg, 0, candidates=[bad], lambda_o=2.0)
    assert r.removals and all(x.reason.startswith("load_failed") for x in r.removals)
    # Dropped from 0.3 m and judged after 0.05 s: still falling fast.
    cfg = drop_cfg.model_copy(update={"drop_clearance_m": 0.3, "settle_time_s": 0.05})
    r = _drop(tmp_path, cfg, 0, lambda_o=1.0)
    assert [x.reason for x in r.removals] == ["moving"] * len(r.removals) and r.removals


def test_interpenetration_is_detected(tmp_path, drop_cfg):
    fm = F.table(tmp_path)
    cube = F.cube_object(tmp_path, "c5", 0.05)
    top = F.TableTop()
    with DropWorld(fm, drop_cfg) as dw:
        T1 = np.eye(4)
        T1[:3, 3] = [0.0, 0.0, 0.725]
        T2 = T1.copy()
        T2[0, 3] += 0.03  # 2 cm overlap
        b1 = dw.world.load_object(cube.urdf_path, T1, 1.0)
        b2 = dw.world.load_object(cube.urdf_path, T2, 1.0)
        assert removal_reason(dw, b1, [b2], cube.hulls, 0, 0.7, top.contains, drop_cfg) == "interpenetrating"
        T2[0, 3] += 0.03
        dw.world.set_pose(b2, T2)
        assert removal_reason(dw, b1, [b2], cube.hulls, 0, 0.7, top.contains, drop_cfg) is None
        # Resting on another object is clutter, not leaving the workspace.
        T3 = T1.copy()
        T3[2, 3] += 0.05
        dw.world.set_pose(b2, T3)
        assert removal_reason(dw, b2, [b1], cube.hulls, 0, 0.7, top.contains, drop_cfg) is None
        T3[2, 3] = 0.025  # on the floor below the table's workspace height
        T3[0, 3] = 0.6
        dw.world.set_pose(b2, T3)
        assert removal_reason(dw, b2, [b1], cube.hulls, 0, 0.7, top.contains, drop_cfg) == "left_workspace"


class _InOrder:
    """Candidates handed out in a fixed order whatever index the drop draws (the drop's
    ``candidates[int(rng.integers(n))]``), to stage a known sequence of placements."""

    def __init__(self, *objects):
        self.objects, self.calls = objects, 0

    def __len__(self):
        return len(self.objects)

    def __bool__(self):
        return True

    def __getitem__(self, index):
        obj = self.objects[min(self.calls, len(self.objects) - 1)]
        self.calls += 1
        return obj


def test_final_settle_after_the_last_removal(tmp_path, drop_cfg):
    """A slab is removed by the last check while a cube rests on it: the cube must settle
    onto the table before the scene is stored (it must not float at the slab's top)."""
    fm = F.table(tmp_path)
    slab = F.cube_object(tmp_path, "slab", 0.05)
    slab_size = (0.2, 0.2, 0.05)
    slab.urdf_path.write_text(F.box_urdf("slab", slab_size, 0.3))
    slab = CandidateObject(object_id="slab", urdf_path=slab.urdf_path, hulls=(F.box_vertices(slab_size),), mass_kg=0.3)
    cube = F.cube_object(tmp_path, "cube", 0.04)
    top = F.TableTop()
    armed = {"calls": 0}

    def sample_position(rng):  # the slab at x = -0.1, then the cube on top of it
        armed["calls"] += 1
        return (0, np.array([-0.1, 0.0, 0.7])) if armed["calls"] == 1 else (0, np.array([-0.05, 0.0, 0.75]))

    def contains(index, xy):  # once the cube is placed, the slab's outer half counts as off the workspace
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        inside = top.contains(index, xy)
        return inside & (xy[:, 0] > -0.12) if armed["calls"] >= 2 else inside

    cfg = drop_cfg.model_copy(update={"min_objects": 2, "max_objects": 2, "attempts_per_object": 1,
                                      "upright_probability": 1.0, "workspace_height_tolerance_m": 0.08})
    with DropWorld(fm, cfg) as dw:
        r = drop_objects(dw, "s", fm, 2.0, _InOrder(slab, cube), sample_position, contains, cfg,
                         np.random.default_rng(0))
        assert [x.object_id for x in r.removals] == ["slab"] and r.removals[0].reason == "overhangs"
        assert [o.object_id for o in r.scene.objects] == ["cube"]
        o = r.scene.objects[0]
        lowest = world_points(o.hulls, o.T_world_obj)[:, 2].min()
        assert lowest == pytest.approx(F.TABLE_SIZE[2], abs=0.003)  # on the table, not at the slab's 0.75 m
        # and at rest: the stored pose is where the world stays
        dw.world.step(dw.world.steps_for(0.5))
        assert np.abs(world_points(o.hulls, dw.world.pose(r.bodies[0])) - world_points(o.hulls, o.T_world_obj)).max() < 1e-3


@pytest.fixture(scope="module")
def asym(tmp_path_factory):
    from asym_objects import candidates, prepare

    root, config = prepare(tmp_path_factory.mktemp("asym_drop"))
    return config, candidates(root)


@pytest.mark.slow
def test_grasp_trials_start_where_the_scene_was_stored(tmp_path, asym):
    """Asymmetric meshes in clutter: the grasp tester's worlds (the one with every object
    dynamic, and a per-target world with static neighbours) start their trials with every
    object within 1 mm of the pose the drop stored (= the rendered pose)."""
    from homegrasp.stages.scenes.grasp_testing import GraspTester
    from homegrasp.stages.scenes.grasp_trial import load_trial_world

    config, cands = asym
    cfg = config.scenes.drop
    fm = F.table(tmp_path)
    top = F.TableTop(margin=0.12)
    worst = 0.0
    n_objects = 0
    for seed in (1, 2):
        with DropWorld(fm, cfg) as dw:
            r = drop_objects(dw, f"s{seed}", fm, 6.0, [cands[k] for k in sorted(cands)], top.sample_position,
                             top.contains, cfg, np.random.default_rng(seed))
        scene = r.scene
        assert len(scene.objects) >= 3
        n_objects += len(scene.objects)
        with GraspTester(scene, config.gripper, config.scenes.grasp_test) as tester:
            for o in scene.objects:
                stored = world_points(o.hulls, o.T_world_obj)
                worst = max(worst, np.linalg.norm(world_points(o.hulls, tester.T_world_obj[o.instance]) - stored,
                                                  axis=1).max())
                # the per-target world of the fast mode: neighbours static (fixed base)
            static = frozenset(tester.bodies) - {0}
            sim = load_trial_world(scene, config.gripper, config.scenes.grasp_test, static, tester.T_world_obj)
            try:
                for o in scene.objects:
                    T = sim.world.pose(sim.bodies[o.instance])
                    worst = max(worst, np.linalg.norm(world_points(o.hulls, T) - world_points(o.hulls, o.T_world_obj),
                                                      axis=1).max())
            finally:
                sim.close()
    assert {o.object_id.split("--")[0] for o in scene.objects} <= {"asym", "pmug"}
    assert n_objects >= 6 and worst <= 1e-3, worst
