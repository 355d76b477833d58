"""python-fcl gripper model against analytic obstacles (real fcl, no mocks)."""

import numpy as np
import trimesh

from homegrasp.schemas.conventions import make_transform, rotation_about_x
from homegrasp.schemas.gripper import GRIPPER_PRESETS
from homegrasp.stages.sim.gripper_collision import (
    box_gripper,
    merge_obstacles,
    obstacle_from_hulls,
    obstacle_from_mesh,
    poses_collide,
)

CUBE = trimesh.creation.box((0.05, 0.05, 0.05))


def _poses(xs):
    return np.stack([make_transform(np.eye(3), [x, 0.0, 0.0]) for x in xs])


def test_open_gripper_around_cube_is_free_and_shifted_collides():
    g = box_gripper(GRIPPER_PRESETS["pal"])
    obs = obstacle_from_hulls([CUBE.vertices])
    # centred: pads at |x| >= 0.04 clear the 2.5 cm half-width; shifted by 2 cm a pad enters the cube
    hit = poses_collide(g, _poses([0.0, 0.02, -0.02, 0.5]), 0.08, obs)
    assert hit.tolist() == [False, True, True, False]
    # closing to 4 cm puts the pads inside the 5 cm cube
    assert poses_collide(g, _poses([0.0]), np.array([0.04]), obs).tolist() == [True]


def test_all_orientations_about_x_around_cube_free_but_palm_hits_when_too_deep():
    g = box_gripper(GRIPPER_PRESETS["pal"])
    obs = obstacle_from_hulls([CUBE.vertices])
    R = rotation_about_x(np.arange(12) * np.pi / 6)
    T = make_transform(R, np.zeros((12, 3)))
    assert not poses_collide(g, T, 0.08, obs).any()
    # TCP 13 cm past the cube centre along +z: the palm box (12-16 cm behind the TCP) overlaps the cube.
    deep = make_transform(np.eye(3), [0.0, 0.0, 0.13])[None]
    assert poses_collide(g, deep, 0.08, obs).tolist() == [True]


def test_mesh_obstacle_and_merge():
    g = box_gripper(GRIPPER_PRESETS["pal"])
    plane = trimesh.creation.box((1.0, 1.0, 0.02))
    floor = obstacle_from_mesh(plane.vertices, plane.faces, make_transform(np.eye(3), [0, 0, -0.2]))
    both = merge_obstacles(floor, obstacle_from_hulls([CUBE.vertices]))
    T = np.stack([make_transform(np.eye(3), [0, 0, z]) for z in (0.0, -0.19)])
    assert poses_collide(g, T, 0.08, floor).tolist() == [False, True]
    assert poses_collide(g, _poses([0.02]), 0.08, both).tolist() == [True]
