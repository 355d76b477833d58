"""The one helper per concept (CONTRIBUTING "One helper per concept"): camera projection,
quaternions, the OBJ writer/parser and area-weighted triangle sampling."""

from __future__ import annotations

import numpy as np
import trimesh

from homegrasp.pipeline.io.meshes import read_obj, read_obj_pieces, write_obj
from homegrasp.schemas.conventions import (
    canonical_quat,
    deproject,
    intrinsic_matrix,
    look_at,
    project,
    quat_multiply,
    quat_to_matrix,
)
from homegrasp.stages.sampling import sample_triangles

K = intrinsic_matrix(600.0, 580.0, 319.5, 241.25)


def test_project_takes_points_first_and_inverts_deproject():
    rng = np.random.default_rng(0)
    p = np.column_stack([rng.uniform(-0.3, 0.3, (50, 2)), rng.uniform(0.4, 1.5, 50)])
    uv = project(p, K)
    assert uv.shape == (50, 2)
    assert np.allclose(deproject(uv, p[:, 2], K), p, atol=1e-12)
    assert np.array_equal(project(p[7], K), uv[7])                      # (3,) -> (2,)
    assert np.allclose(project(np.array([0.0, 0.0, 1.0]), K), [K[0, 2], K[1, 2]])
    # right of the optical axis is +u, below it +v (OpenCV)
    assert project(np.array([0.1, 0.0, 1.0]), K)[0] > K[0, 2] and project(np.array([0.0, 0.1, 1.0]), K)[1] > K[1, 2]


def test_look_at_is_an_upright_opencv_camera():
    T = look_at(np.array([0.4, -1.0, 1.3]), np.array([0.0, 0.2, 0.6]))
    R = T[:3, :3]
    assert np.allclose(R.T @ R, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
    assert abs(R[2, 0]) < 1e-12                      # x level with the floor
    assert R[2, 1] < 0                               # y (image down) points down in the world
    target_cam = np.linalg.inv(T) @ np.array([0.0, 0.2, 0.6, 1.0])
    assert np.allclose(project(target_cam[:3], K), [K[0, 2], K[1, 2]])


def test_quaternion_helpers_agree():
    rng = np.random.default_rng(1)
    a, b = canonical_quat(rng.normal(size=(20, 4))), canonical_quat(rng.normal(size=(20, 4)))
    assert np.allclose(quat_to_matrix(quat_multiply(a, b)), quat_to_matrix(a) @ quat_to_matrix(b), atol=1e-12)
    assert np.allclose(quat_to_matrix(np.array([np.cos(0.25), 0.0, 0.0, np.sin(0.25)]))[:2, 0], [np.cos(0.5), np.sin(0.5)])


def test_obj_round_trip_and_pieces(tmp_path):
    a = trimesh.creation.box((0.1, 0.2, 0.3))
    b = trimesh.creation.icosphere(1, radius=0.05)
    path = tmp_path / "two.obj"
    write_obj(path, [(a.vertices, a.faces), (b.vertices, b.faces)], names=["box", "ball"], header="test")
    text = path.read_text().splitlines()
    assert text[0] == "# test" and text[1] == "o box" and "o ball" in text
    v, f = read_obj(path)
    assert np.allclose(v, np.concatenate([a.vertices, b.vertices]), atol=1e-9)
    assert np.array_equal(f, np.concatenate([a.faces, b.faces + len(a.vertices)]))
    pieces = read_obj_pieces(path)
    assert [len(p) for p in pieces] == [len(a.vertices), len(b.vertices)]
    write_obj(tmp_path / "one.obj", [(a.vertices, a.faces)], float_format=".6f")
    assert (tmp_path / "one.obj").read_text().startswith("v -0.050000 -0.100000 -0.150000\n")
    assert read_obj_pieces(tmp_path / "one.obj") is None


def test_sample_triangles_draw_order_and_area_weighting():
    tris = np.array([[[0, 0], [1, 0], [0, 1]], [[0, 0], [3, 0], [0, 3]]], dtype=np.float64)  # areas 0.5, 4.5
    areas = np.array([0.5, 4.5])
    pts, face = sample_triangles(tris, areas, 4000, np.random.default_rng(3))
    rng = np.random.default_rng(3)
    expect_face = rng.choice(2, size=4000, p=areas / areas.sum())
    r1, r2 = rng.random(4000), rng.random(4000)
    assert np.array_equal(face, expect_face)
    s = np.sqrt(r1)[:, None]
    t = tris[expect_face]
    assert np.allclose(pts, (1 - s) * t[:, 0] + s * (1 - r2[:, None]) * t[:, 1] + s * r2[:, None] * t[:, 2])
    assert abs(np.mean(face == 1) - 0.9) < 0.03
    assert (pts.sum(axis=1) <= np.where(face == 1, 3.0, 1.0) + 1e-12).all() and (pts >= 0).all()
