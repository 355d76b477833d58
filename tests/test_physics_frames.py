"""The physics wrapper speaks about the object (link) frame, on asymmetric real meshes.

pybullet rotates a body's inertial frame onto the principal axes of its inertia tensor
(URDF_USE_INERTIA_FROM_FILE with off-diagonal terms) and reports base poses of that
frame. These tests load prepared objects (duck, bunny, torus, procedural mug, OCRTOC
meshes when ``../shared/data`` is present), move, step and read them back through
``PhysicsWorld`` and compare where the pose says the hull vertices are with where
pybullet itself holds its collision vertices (``getMeshData`` + its own base pose), at
scale 1 and ≠ 1, dynamic and fixed-base.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from homegrasp.schemas.conventions import make_transform
from homegrasp.stages.sim.physics import PhysicsWorld

from asym_objects import candidates, prepare
from conftest import SHARED_DATA

TOL_M = 1e-4  # SPEC of issue 9: vertices where the pose says within 0.1 mm


def _prepare(tmp, shared: bool) -> dict[str, object]:
    root, _ = prepare(tmp, SHARED_DATA if shared else None)
    return {oid: (c.urdf_path, list(c.hulls)) for oid, c in candidates(root).items()}


@pytest.fixture(scope="module")
def prepared(tmp_path_factory):
    return _prepare(tmp_path_factory.mktemp("frames"), shared=False)


@pytest.fixture(scope="module")
def prepared_ocrtoc(tmp_path_factory):
    if not SHARED_DATA.is_dir():
        pytest.skip("../shared/data is not present")
    units = _prepare(tmp_path_factory.mktemp("frames_ocrtoc"), shared=True)
    return {k: v for k, v in units.items() if k.startswith("ocrtoc--")}


def _vertex_error(world: PhysicsWorld, body: int, hulls, scale: float) -> float:
    """Largest distance (m) from pybullet's own world-space collision vertices to the hull
    vertices placed by ``world.pose``. pybullet drops redundant (near-coplanar) hull
    vertices, so the reverse direction is checked on the extremes: both sets have the same
    world bounding box."""
    T = world.pose(body)
    ours = np.concatenate(hulls) * scale @ T[:3, :3].T + T[:3, 3]
    theirs = world.collision_vertices(body)
    assert len(theirs) >= 0.9 * len(ours)
    extremes = max(np.abs(ours.min(0) - theirs.min(0)).max(), np.abs(ours.max(0) - theirs.max(0)).max())
    return max(float(cKDTree(ours).query(theirs)[0].max()), float(extremes))


def _random_pose(rng, z: float) -> np.ndarray:
    return make_transform(Rotation.random(random_state=rng).as_matrix(),
                          np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), z]))


def _exercise(urdf, hulls, scale: float, fixed: bool, rng) -> dict[str, float]:
    """Load, read back, move, step: the vertex error (m) after each, plus the frame angle."""
    out = {}
    with PhysicsWorld() as world:
        floor = world.load_floor()
        T0 = _random_pose(rng, 0.4)
        body = world.load_urdf(urdf, T0, scale=scale, fixed=True) if fixed else world.load_object(urdf, T0, scale)
        out["angle_deg"] = float(np.degrees(Rotation.from_matrix(world.link_inertial(body)[:3, :3]).magnitude()))
        assert np.allclose(world.pose(body), T0, atol=1e-9)
        out["loaded"] = _vertex_error(world, body, hulls, scale)
        T1 = _random_pose(rng, 0.3)
        world.set_pose(body, T1)
        assert np.allclose(world.pose(body), T1, atol=1e-9)
        out["moved"] = _vertex_error(world, body, hulls, scale)
        world.step(world.steps_for(1.5))
        out["stepped"] = _vertex_error(world, body, hulls, scale)
        if not fixed:
            # Independent witness: lying on the floor (maybe still rolling), the lowest hull
            # vertex at the read-back pose touches z = 0 up to pybullet's contact slop.
            assert floor in world.contact_bodies(body)
            T = world.pose(body)
            out["floor_gap"] = float((np.concatenate(hulls) * scale @ T[:3, :3].T + T[:3, 3])[:, 2].min())
    return out


# the mesh frame differs from pybullet's principal-axes frame by these angles (degrees)
MIN_FRAME_ANGLE = {"asym--duck": 30.0, "asym--torus": 10.0, "asym--bunny": 5.0, "pmug--004-mug": 2.0}


@pytest.mark.slow
@pytest.mark.parametrize("scale", [1.0, 1.37])
def test_wrapper_poses_are_object_frame_poses(prepared, scale):
    assert set(MIN_FRAME_ANGLE) <= set(prepared)
    rng = np.random.default_rng(9)
    for oid in sorted(MIN_FRAME_ANGLE):
        urdf, hulls = prepared[oid]
        r = _exercise(urdf, hulls, scale, False, rng)
        # the frames really differ (so a wrapper without the conversion would fail below)
        assert r["angle_deg"] > MIN_FRAME_ANGLE[oid], (oid, r)
        for step in ("loaded", "moved", "stepped"):
            assert r[step] <= TOL_M, (oid, step, r)
        assert abs(r["floor_gap"]) < 1e-3, (oid, r)


@pytest.mark.slow
def test_fixed_base_bodies_use_the_same_frame(prepared):
    rng = np.random.default_rng(10)
    for oid in sorted(MIN_FRAME_ANGLE):
        urdf, hulls = prepared[oid]
        r = _exercise(urdf, hulls, 1.21, True, rng)
        for step in ("loaded", "moved", "stepped"):
            assert r[step] <= TOL_M, (oid, step, r)


@pytest.mark.slow
def test_inertial_origin_offset_is_converted_and_scaled(prepared, tmp_path):
    """A URDF whose <inertial><origin> is shifted and rotated: pybullet's base frame is that
    (scaled) origin; the wrapper still places and reports the link frame."""
    urdf, hulls = prepared["asym--duck"]
    text = urdf.read_text()
    old = '<origin xyz="0 0 0" rpy="0 0 0"/>\n      <mass'
    assert old in text
    shifted = tmp_path / "object.urdf"
    shifted.write_text(text.replace(old, '<origin xyz="0.01 -0.02 0.03" rpy="0.2 0.1 -0.3"/>\n      <mass'))
    for name in ("visual.obj", "collision.obj"):
        (tmp_path / name).write_bytes((urdf.parent / name).read_bytes())
    rng = np.random.default_rng(11)
    for scale, fixed in ((1.0, False), (2.0, False), (2.0, True)):
        with PhysicsWorld() as world:
            body = world.load_urdf(shifted, _random_pose(rng, 0.5), scale=scale, fixed=fixed)
            assert np.allclose(world.link_inertial(body)[:3, 3], scale * np.array([0.01, -0.02, 0.03]), atol=1e-9)
        r = _exercise(shifted, hulls, scale, fixed, rng)
        for step in ("loaded", "moved", "stepped"):
            assert r[step] <= TOL_M, (scale, fixed, step, r)


@pytest.mark.slow
def test_ocrtoc_meshes_keep_their_frame(prepared_ocrtoc):
    assert len(prepared_ocrtoc) >= 10
    rng = np.random.default_rng(12)
    rotated = 0
    for oid in sorted(prepared_ocrtoc):
        urdf, hulls = prepared_ocrtoc[oid]
        r = _exercise(urdf, hulls, 1.13, False, rng)
        rotated += r["angle_deg"] > 2.0
        for step in ("loaded", "moved", "stepped"):
            assert r[step] <= TOL_M, (oid, step, r)
        assert abs(r["floor_gap"]) < 1e-3, (oid, r)
    assert rotated >= len(prepared_ocrtoc) // 2  # most real meshes have a rotated principal frame


def test_gripper_base_frame_is_its_inertial_frame():
    """gripper_sim moves the gripper with raw resetBasePositionAndOrientation and
    constraint poses: that is only right while its base inertial frame is the link (TCP) frame."""
    from homegrasp.schemas.gripper import GRIPPER_PRESETS
    from homegrasp.stages.sim.gripper_sim import GripperBody

    with PhysicsWorld() as world:
        for spec in GRIPPER_PRESETS.values():
            g = GripperBody(world, spec, 1.0, spec.max_force_n, 100.0)
            assert np.allclose(world.link_inertial(g.body), np.eye(4), atol=1e-12)
            T = _random_pose(np.random.default_rng(1), 0.5)
            g.teleport(T)
            assert np.allclose(g.tcp_pose(), T, atol=1e-9)


def test_batched_quaternions_are_those_of_each_pose():
    """``rotations_to_quats`` of a stack gives, bit for bit, what ``matrix_to_pose`` gives for each
    rotation alone (the grasp tester converts a batch's rotations in one call), also for
    matrices that scipy orthonormalises first."""
    from homegrasp.stages.sim.physics import matrix_to_pose, rotations_to_quats

    R = Rotation.random(500, random_state=3).as_matrix()
    R[:50] += np.random.default_rng(4).normal(0.0, 1e-7, (50, 3, 3))  # not orthogonal within 1e-12
    batch = rotations_to_quats(R)
    for r, q in zip(R, batch, strict=True):
        assert np.array(q).tobytes() == np.array(matrix_to_pose(make_transform(r, np.zeros(3)))[1]).tobytes()
    assert rotations_to_quats(np.zeros((0, 3, 3))) == []
