"""Scene drop (Alg. 5.1) and the physics wrapper, in real pybullet."""

from __future__ import annotations

import numpy as np
import pytest
import scenes_fixtures as F

from schemas.config import load_config
from schemas.config.scenes import DropConfig
from stages.physics import PhysicsWorld
from stages.scene_drop import CandidateObject, DropWorld, drop_objects, drop_pose, number_of_objects, removal_reason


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
        assert not world._states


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
