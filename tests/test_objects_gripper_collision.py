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


def test_box_separation_pretest_only_skips_pairs_fcl_finds_apart():
    """``_boxes_separated`` is a pre-test: every oriented box it calls apart from an axis-aligned
    box is farther than the slack from it by fcl's distance, and no such pair collides."""
    import fcl
    from scipy.spatial.transform import Rotation

    from homegrasp.schemas.tolerances import SEPARATION_SLACK_M
    from homegrasp.stages.sim.gripper_collision import _boxes_separated

    rng = np.random.default_rng(4)
    n = 400
    R = Rotation.random(n, random_state=5).as_matrix()
    half = rng.uniform(0.002, 0.05, (n, 3))
    lo = rng.uniform(-0.05, 0.0, (n, 3))
    hi = lo + rng.uniform(0.001, 0.08, (n, 3))
    centre = rng.uniform(-0.12, 0.12, (n, 3))
    apart = _boxes_separated(R, centre, half, lo, hi)
    assert 0 < apart.sum() < n
    request = fcl.CollisionRequest()
    for i in np.flatnonzero(apart):
        a = fcl.CollisionObject(fcl.Box(*(2.0 * half[i])), fcl.Transform(R[i], centre[i]))
        b = fcl.CollisionObject(fcl.Box(*(hi[i] - lo[i])), fcl.Transform(0.5 * (lo[i] + hi[i])))
        assert not fcl.collide(a, b, request, fcl.CollisionResult())
        assert fcl.distance(a, b, fcl.DistanceRequest(), fcl.DistanceResult()) > SEPARATION_SLACK_M
    # with and without the pre-test, the gripper's answers at poses around a cube are the same
    from homegrasp.stages.sim.gripper_collision import _shapes_collide, box_poses

    gripper = box_gripper(GRIPPER_PRESETS["pal"])
    cube = obstacle_from_hulls([CUBE.vertices])
    T = np.stack([make_transform(r, t) for r, t in zip(Rotation.random(300, random_state=6).as_matrix(),
                                                      rng.uniform(-0.12, 0.12, (300, 3)))])
    poses = box_poses(gripper, T, gripper.spec.max_opening_m)
    radius = np.linalg.norm(gripper.half_extents, axis=1)
    with_test = _shapes_collide(gripper.objects, radius, poses, cube, gripper.half_extents, solid_boxes=True)
    without = _shapes_collide(gripper.objects, radius, poses, cube)
    assert 0 < with_test.sum() < len(T)
    np.testing.assert_array_equal(with_test, without)


def test_box_against_faces_decides_only_what_fcl_finds():
    """``_box_against_faces`` decides pairs without fcl: every oriented box it calls inside a
    convex hull (a corner deeper than the slack) collides with it by fcl, every box it calls
    apart (all corners beyond the slack outside one face plane) is farther than the slack by
    fcl's distance; a mesh part (fcl only sees its surface) is never decided."""
    import fcl
    from scipy.spatial.transform import Rotation

    from homegrasp.schemas.tolerances import SEPARATION_SLACK_M
    from homegrasp.stages.sim.gripper_collision import _box_against_faces, merge_obstacles

    rng = np.random.default_rng(8)
    hull = obstacle_from_hulls([trimesh.creation.icosphere(subdivisions=1, radius=0.04).vertices])
    mesh = obstacle_from_mesh(CUBE.vertices, CUBE.faces)
    both = merge_obstacles(hull, mesh)
    n = 400
    R = Rotation.random(n, random_state=9).as_matrix()
    half = rng.uniform(0.002, 0.03, (n, 3))
    centre = rng.uniform(-0.07, 0.07, (n, 3))
    parts = np.zeros(n, dtype=np.int64)
    inside, apart = _box_against_faces(R, centre, half, both.part_planes, parts)
    assert 0 < inside.sum() < n and 0 < apart.sum() < n and not (inside & apart).any()
    request = fcl.CollisionRequest()
    for i in np.flatnonzero(inside | apart):
        box = fcl.CollisionObject(fcl.Box(*(2.0 * half[i])), fcl.Transform(R[i], centre[i]))
        assert fcl.collide(box, both.objects[0], request, fcl.CollisionResult()) == bool(inside[i])
        if apart[i]:
            assert fcl.distance(box, both.objects[0], fcl.DistanceRequest(), fcl.DistanceResult()) > SEPARATION_SLACK_M
    # the pairs of one call may mix parts: each pair is tested against its own part's faces only
    mixed = rng.integers(0, 2, n)
    inside_m, apart_m = _box_against_faces(R, centre, half, both.part_planes, mixed)
    np.testing.assert_array_equal(inside_m, inside & (mixed == 0))
    np.testing.assert_array_equal(apart_m, apart & (mixed == 0))


def test_pretests_give_fcls_answers_on_a_concave_compound():
    """The pre-tests (boxes apart, a face plane of a convex part with the whole box outside it, a
    box corner deep inside a convex part) on pybullet's duck, a
    concave shape of five V-HACD pieces, with the box gripper and with convex pieces: the answers at
    poses all around and into it are exactly those of fcl alone."""
    import os

    import pybullet_data
    from scipy.spatial.transform import Rotation

    from homegrasp.stages.sim.gripper_collision import _shapes_collide, box_poses, convex_gripper, piece_poses

    duck = trimesh.load(os.path.join(pybullet_data.getDataPath(), "duck_vhacd.obj"), force="mesh")
    pieces = [p.vertices * 0.06 for p in duck.split(only_watertight=False)]   # ~10 cm long, as in the URDF
    assert len(pieces) == 5
    obstacle = obstacle_from_hulls(pieces)
    rng = np.random.default_rng(11)
    centre = 0.5 * (obstacle.lo + obstacle.hi)
    T = np.stack([make_transform(r, centre + t) for r, t in zip(Rotation.random(300, random_state=12).as_matrix(),
                                                               rng.uniform(-0.12, 0.12, (300, 3)))])
    boxes = box_gripper(GRIPPER_PRESETS["pal"])
    poses = box_poses(boxes, T, boxes.spec.max_opening_m)
    radius = np.linalg.norm(boxes.half_extents, axis=1)
    with_tests = _shapes_collide(boxes.objects, radius, poses, obstacle, boxes.half_extents, solid_boxes=True)
    assert 0 < with_tests.sum() < len(T)
    np.testing.assert_array_equal(with_tests, _shapes_collide(boxes.objects, radius, poses, obstacle))
    convex = convex_gripper([b.vertices for b in (trimesh.creation.box((0.01, 0.05, 0.11)),
                                                  trimesh.creation.box((0.11, 0.06, 0.04)))], 0.08)
    cposes = piece_poses(convex, T)
    with_tests = _shapes_collide(convex.objects, convex.radius, cposes, obstacle, convex.half_extents)
    assert 0 < with_tests.sum() < len(T)
    np.testing.assert_array_equal(with_tests, _shapes_collide(convex.objects, convex.radius, cposes, obstacle))
