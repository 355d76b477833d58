"""Contact projection (Alg. 5.3): visibility by de-projection and ray test, per-pixel rule."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from homegrasp.schemas.config import load_config
from homegrasp.schemas.conventions import look_at, make_transform, project, quat_to_matrix, rotation_about_x
from homegrasp.schemas.outcomes import SEG_FIRST_OBJECT, SEG_FLOOR, SEG_FURNITURE
from homegrasp.stages.scenes.contact_projection import GraspRecords, per_pixel_winners, visible_grasps
from homegrasp.stages.scenes.rendering import intrinsics, render
from homegrasp.stages.sim.physics import PhysicsWorld

import scenes_fixtures as F

EDGE = 0.05
A = np.array([0.0, -0.1, 0.7 + EDGE / 2])   # front cube
B = np.array([0.0, 0.05, 0.7 + EDGE / 2])   # directly behind A, hidden from the camera
C = np.array([0.2, -0.05, 0.7 + EDGE / 2])  # free-standing
CAM = look_at(np.array([0.0, -0.6, 0.7 + EDGE / 2]), np.array([0.0, 0.0, 0.7 + EDGE / 2]))


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("proj")
    fm = F.table(tmp)
    cube = F.cube_object(tmp, "cube", EDGE)
    cfg = load_config("tiny").scenes
    with PhysicsWorld() as world:
        floor = world.load_floor()
        table = world.load_urdf(fm.urdf_path, fixed=True)
        bodies = np.array([world.load_urdf(cube.urdf_path, make_transform(np.eye(3), p), fixed=True) for p in (A, B, C)])
        seg_map = {floor: SEG_FLOOR, table: SEG_FURNITURE, **{int(b): SEG_FIRST_OBJECT + i for i, b in enumerate(bodies)}}
        depth, seg = render(world, CAM, cfg.render, seg_map)
        yield world, bodies, depth, seg, cfg


def _records(centres, instances, axes, success=None, omega=None) -> GraspRecords:
    """Grasps across a cube: contacts at centre ± EDGE/2 along ``axes`` (unit vectors)."""
    n = len(centres)
    centres = np.asarray(centres, dtype=np.float64)
    axes = np.asarray(axes, dtype=np.float64)
    contacts = np.stack([centres - axes * EDGE / 2, centres + axes * EDGE / 2], axis=1)
    # Grasp frame: x = closing axis, z = top-down approach, rotated by omega about x.
    T = np.zeros((n, 4, 4))
    for i in range(n):
        x = axes[i]
        z = np.array([0.0, 0.0, -1.0])
        y = np.cross(z, x)
        R = np.stack([x, y, z], axis=1) @ rotation_about_x(np.array([0.0 if omega is None else omega[i]]))[0]
        T[i] = make_transform(R, centres[i])
    return GraspRecords(contacts=contacts, T_world_tcp=T, width=np.full(n, EDGE),
                        success=np.ones(n, bool) if success is None else np.asarray(success),
                        eps_fc=np.full(n, 0.9), instance=np.asarray(instances), grasp_index=np.arange(n),
                        run_index=np.zeros(n, int), orientation_index=np.zeros(n, int),
                        outcomes=np.zeros((n, 12), np.uint8))


def _visible(scene, rec):
    world, bodies, depth, seg, cfg = scene
    return visible_grasps(rec, CAM, intrinsics(cfg.render), depth, depth, bodies, world, cfg.projection)


Y = [0.0, 1.0, 0.0]
X = [1.0, 0.0, 0.0]


def test_front_contact_is_visible_and_columns_are_consistent(scene):
    out = _visible(scene, _records([A, C], [0, 2], [Y, Y]))
    assert len(out["uv"]) == 2
    world, bodies, depth, seg, cfg = scene
    K = intrinsics(cfg.render)
    front = np.array([A - np.array(Y) * EDGE / 2, C - np.array(Y) * EDGE / 2])
    p_cam = (np.linalg.inv(CAM) @ np.c_[front, np.ones(2)].T).T[:, :3]
    assert np.array_equal(out["uv"], np.round(project(p_cam, K)).astype(np.int32))
    assert out["contact_depth"] == pytest.approx(p_cam[:, 2], abs=1e-5)
    assert np.all(seg[out["uv"][:, 1], out["uv"][:, 0]] == SEG_FIRST_OBJECT + out["instance"])
    # Quaternion in the camera frame reproduces R_cam_grasp; top-down approach: beta = 0, psi = 90°.
    R_cam = quat_to_matrix(out["quat_cam"].astype(np.float64))
    assert np.allclose(R_cam[:, :, 2] @ np.array([0.0, 0.0, 1.0]), 0.0, atol=1e-6)
    assert out["beta"] == pytest.approx([0.0, 0.0], abs=1e-6)
    assert out["psi"] == pytest.approx([np.pi / 2] * 2, abs=1e-6)
    assert out["tcp_cam"][:, 2] == pytest.approx(p_cam[:, 2] + EDGE / 2, abs=1e-5)
    assert out["noisy_valid"].all()


def test_occluded_object_has_no_visible_contacts(scene):
    out = _visible(scene, _records([B, B, B], [1, 1, 1], [Y, X, [0.0, 0.0, 1.0]]))
    assert len(out["uv"]) == 0


def test_nearer_contact_hidden_behind_own_object_is_not_stored(scene):
    # Closing along x: both contacts on side faces edge-on to the camera; the pixel of the
    # nearer one shows A's front face 2.5 cm closer, so de-projection rejects it.
    out = _visible(scene, _records([A], [0], [X]))
    assert len(out["uv"]) == 0


def test_per_pixel_success_then_smaller_psi(scene):
    # Four records with the same contacts (same pixel) and different approach directions.
    rec = _records([A] * 4, [0] * 4, [Y] * 4, success=[False, True, True, False])
    T = rec.T_world_tcp.copy()
    frontal = np.stack([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]], axis=1)  # z along the view (+y)
    T[1, :3, :3] = frontal  # psi = 0
    T[3, :3, :3] = frontal
    rec = replace(rec, T_world_tcp=T)
    out = _visible(scene, rec)
    assert len(out["uv"]) == 1 and out["success"][0]
    assert out["grasp_index"][0] == 1 and out["psi"][0] == pytest.approx(0.0, abs=1e-6)
    assert out["beta"][0] == pytest.approx(np.pi / 2, abs=1e-6)
    # Among failures the first stays, even when a later one has a smaller psi.
    fail_only = _visible(scene, replace(rec, success=np.zeros(4, bool)))
    assert fail_only["grasp_index"].tolist() == [0]


def test_per_pixel_winners_rule():
    pixel = np.array([5, 5, 5, 7, 7, 9])
    success = np.array([False, True, True, False, False, True])
    psi = np.array([0.1, 0.9, 0.4, 0.0, 0.2, 1.0])
    assert per_pixel_winners(pixel, success, psi).tolist() == [2, 3, 5]
