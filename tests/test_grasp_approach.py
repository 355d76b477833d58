"""The omega = 0 approach of a sampled grasp is uniform about its contact axis (issue 9, item 6).

Proven on an asymmetric shape (the procedural mug: a handle on one side), with the real
sampler, ray caster and python-fcl gripper model."""

import numpy as np
import pytest
from scipy import stats

from homegrasp.schemas.config import load_config
from homegrasp.schemas.conventions import make_transform, orientation_angles, rotation_about_x
from homegrasp.stages.objects.grasp_sampling import APPROACH_RULE, approach_angles, grasp_table, reference_frames
from homegrasp.stages.objects.procedural_objects import make_builtin
from homegrasp.stages.sim.gripper_collision import box_gripper, obstacle_from_hulls, poses_collide

CFG = load_config("tiny", overrides={"grasps": {"target_count": 400, "max_attempts": 4000}})


def _rng(seed: int) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(seed))


@pytest.fixture(scope="module")
def mug():
    mesh, parts = make_builtin("procedural-household", "004-mug", "procedural-household--004-mug")
    com = mesh.center_mass
    mesh.apply_translation(-com)
    return mesh, [p - com for p in parts]


@pytest.fixture(scope="module")
def mug_grasps(mug):
    mesh, hulls = mug
    return grasp_table("mug", mesh, hulls, CFG, _rng(11))


def test_approach_uniform_about_contact_axis(mug_grasps):
    g = mug_grasps
    assert len(g) >= 300
    T = g.T_obj_tcp
    # The frame is still the grasp frame: x along the contacts, z ⊥ x, right-handed, origin at the midpoint.
    x = g.contacts[:, 1] - g.contacts[:, 0]
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    assert np.allclose(T[:, :3, 0], x) and np.allclose(T[:, :3, 3], g.contacts.mean(axis=1))
    assert np.allclose(np.einsum("nij,nik->njk", T[:, :3, :3], T[:, :3, :3]), np.eye(3), atol=1e-9)
    assert np.allclose(np.linalg.det(T[:, :3, :3]), 1.0)
    # The angle about x from the old rule's direction (closest to -z_obj) is uniform on [0, 2pi).
    alpha = approach_angles(T)
    assert stats.kstest(alpha / (2 * np.pi), "uniform").pvalue > 0.01
    # ... and so is the angle of the approach to -z of the object frame (no 30 deg lattice):
    beta_obj = np.degrees(np.arccos(np.clip(-T[:, 2, 2], -1.0, 1.0)))
    near_lattice = np.abs(beta_obj - 30.0 * np.round(beta_obj / 30.0)) <= 1.0
    assert near_lattice.mean() < 0.15  # the old rule put every ω = 0 at the smallest β
    ref = reference_frames(g.contacts)
    assert np.mean(np.einsum("ij,ij->i", T[:, :3, 2], ref[:, :3, 2]) > 0.999) < 0.05
    assert "U[0, 2pi)" in APPROACH_RULE and g.summary.approach_rule == APPROACH_RULE


def test_approach_deterministic_for_the_same_seed(mug, mug_grasps):
    mesh, hulls = mug
    again = grasp_table("mug", mesh, hulls, CFG, _rng(11))
    assert np.array_equal(again.T_obj_tcp, mug_grasps.T_obj_tcp)
    assert np.array_equal(again.collision_free, mug_grasps.collision_free)
    other = grasp_table("mug", mesh, hulls, CFG, _rng(12))
    assert not np.allclose(approach_angles(other.T_obj_tcp)[:50], approach_angles(mug_grasps.T_obj_tcp)[:50])


def test_collision_mask_relative_to_the_drawn_approach(mug, mug_grasps):
    _, hulls = mug
    g = mug_grasps
    mixed = np.flatnonzero((g.collision_free != 0) & (g.collision_free != 4095))
    assert len(mixed) >= 10  # grasps that collide at some orientations and not at others (handle, rim)
    rows = mixed[:: max(1, len(mixed) // 12)][:12]
    model = box_gripper(CFG.gripper)
    obstacle = obstacle_from_hulls(hulls)
    omegas = orientation_angles(CFG.grasps.orientations)
    for k in (0, 1, 4, 7, 11):
        T = g.T_obj_tcp[rows] @ make_transform(rotation_about_x(np.full(len(rows), omegas[k])), np.zeros((len(rows), 3)))
        hit = poses_collide(model, T, CFG.gripper.max_opening_m, obstacle)
        bit = ((g.collision_free[rows].astype(np.int64) >> k) & 1).astype(bool)
        assert np.array_equal(bit, ~hit), f"orientation {k}"
    # Bit k refers to ω_k about the *stored* ω = 0, not about the reference rule: at the
    # reference frame the mask would be a rotated copy (differs for some grasps).
    ref = reference_frames(g.contacts[rows])
    hit_ref = poses_collide(model, ref, CFG.gripper.max_opening_m, obstacle)
    assert not np.array_equal(~hit_ref, (g.collision_free[rows] & 1).astype(bool))
