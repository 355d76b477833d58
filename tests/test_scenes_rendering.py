"""Camera pose, exact intrinsics and depth/segmentation rendering, in real pybullet."""

from __future__ import annotations

import numpy as np
import pytest

from homegrasp.schemas.config import load_config
from homegrasp.schemas.conventions import DegenerateView, deproject, look_at, project
from homegrasp.schemas.outcomes import SEG_EMPTY, SEG_FIRST_OBJECT, SEG_FLOOR
from homegrasp.stages.scenes.rendering import intrinsics, number_of_images, render, sample_views, segment_values
from homegrasp.stages.sim.physics import PhysicsWorld


@pytest.fixture(scope="module")
def cfg():
    return load_config("tiny").scenes.render


def test_look_at_keeps_x_parallel_to_the_floor():
    T = look_at(np.array([1.0, -0.5, 1.4]), np.array([0.0, 0.2, 0.6]))
    R = T[:3, :3]
    assert np.allclose(R.T @ R, np.eye(3)) and np.linalg.det(R) == pytest.approx(1.0)
    assert R[2, 0] == pytest.approx(0.0, abs=1e-12)        # x has no world-z component
    assert R[2, 1] < 0.0                                     # y (image down) points downwards
    d = np.array([0.0, 0.2, 0.6]) - np.array([1.0, -0.5, 1.4])
    assert R[:, 2] == pytest.approx(d / np.linalg.norm(d))
    with pytest.raises(DegenerateView):
        look_at(np.array([0.0, 0.0, 2.0]), np.array([0.0, 0.0, 0.5]))


def test_project_deproject_round_trip(cfg):
    K = intrinsics(cfg)
    p = np.array([[0.1, -0.05, 0.8], [-0.3, 0.2, 1.7]])
    uv = project(p, K)
    assert deproject(uv, p[:, 2], K) == pytest.approx(p)


@pytest.mark.parametrize("renderer", ["tiny", "egl"])
def test_rendered_sphere_matches_the_intrinsics(cfg, renderer):
    with PhysicsWorld(renderer=renderer) as world:
        floor = world.load_floor()
        c = world.client
        centre = np.array([0.3, 0.1, 0.5])
        r = 0.05
        body = c.createMultiBody(0, c.createCollisionShape(c.GEOM_SPHERE, radius=r),
                                 c.createVisualShape(c.GEOM_SPHERE, radius=r), centre.tolist())
        T = look_at(np.array([-0.5, -0.2, 1.2]), np.array([0.25, 0.15, 0.45]))
        depth, seg = render(world, T, cfg, {floor: SEG_FLOOR, body: SEG_FIRST_OBJECT})
    assert depth.shape == (cfg.height, cfg.width) and depth.dtype == np.float32 and seg.dtype == np.uint16
    K = intrinsics(cfg)
    p_cam = (np.linalg.inv(T) @ np.append(centre, 1.0))[:3]
    uv = project(p_cam[None], K)[0]
    vv, uu = np.nonzero(seg == SEG_FIRST_OBJECT)
    # The silhouette centroid lies on the projected centre (perspective bias is ~0.1 px here).
    assert abs(uu.mean() - uv[0]) < 0.3 and abs(vv.mean() - uv[1]) < 0.3
    # The depth at the centre pixel de-projects onto the sphere surface.
    ui, vi = np.round(uv).astype(int)
    surf = deproject(np.array([[ui, vi]]), np.array([depth[vi, ui]]), K)[0]
    assert np.linalg.norm(surf - p_cam) == pytest.approx(r, abs=0.004)
    # Floor everywhere else below the horizon; sky (nothing) is 0 depth and segment 0.
    assert (seg == SEG_FLOOR).mean() > 0.5
    assert np.all(depth[seg == SEG_EMPTY] == 0.0)
    assert np.all(depth[seg != SEG_EMPTY] > cfg.near_m)


def test_view_acceptance_gives_up_after_max_rejections(cfg):
    with PhysicsWorld() as world:
        floor = world.load_floor()
        # No object in the world: every view is rejected, so each accepted view costs 26 renders.
        views, rejected = sample_views(world, 2, cfg, {floor: SEG_FLOOR},
                                       lambda r: np.array([0.0, -1.0, 1.2]) + r.uniform(-0.1, 0.1, 3),
                                       lambda r: np.array([0.0, 0.0, 0.5]), np.random.default_rng(0))
    assert len(views) == 2 and rejected == 2 * cfg.max_rejections


def test_number_of_images_has_a_floor(cfg):
    rng = np.random.default_rng(0)
    assert number_of_images(0.0, cfg, rng) == cfg.min_images
    assert number_of_images(500.0, cfg, rng) > 400


def test_frustum_culling_is_conservative(cfg):
    """Boxes the culling rejects never show up in a rendered view."""
    from homegrasp.stages.scenes.rendering import boxes_outside_frustum

    rng = np.random.default_rng(4)
    K = intrinsics(cfg)
    with PhysicsWorld() as world:
        c = world.client
        centres = rng.uniform([-1.0, -1.0, 0.2], [1.0, 1.0, 1.2], size=(12, 3))
        bodies = [c.createMultiBody(0, c.createCollisionShape(c.GEOM_BOX, halfExtents=[0.03] * 3),
                                    c.createVisualShape(c.GEOM_BOX, halfExtents=[0.03] * 3), p.tolist()) for p in centres]
        corners = centres[:, None, :] + 0.03 * np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)])
        culled_any = seen_any = 0
        for _ in range(6):
            T = look_at(rng.uniform([-1.5, -1.5, 1.0], [1.5, -1.0, 1.5]), rng.uniform([-0.3, -0.3, 0.4], [0.3, 0.3, 0.8]))
            _, seg = render(world, T, cfg, {b: SEG_FIRST_OBJECT + i for i, b in enumerate(bodies)})
            visible = np.isin(np.arange(len(bodies)) + SEG_FIRST_OBJECT, seg)
            culled = boxes_outside_frustum(corners, T, K, cfg.width, cfg.height, cfg.far_m)
            assert not np.any(culled & visible)
            culled_any += culled.sum()
            seen_any += visible.sum()
    assert culled_any > 0 and seen_any > 0


def test_segment_values_map_body_ids_through_the_table_and_blank_the_rest():
    rng = np.random.default_rng(4)
    ids = rng.integers(-1, 12, size=(40, 50))
    empty = rng.random((40, 50)) < 0.1
    mapping = {0: 1, 1: 2, 5: 3, 7: 9}
    got = segment_values(ids, empty, mapping)
    want = np.array([[0 if e else mapping.get(int(b), 0) for b, e in zip(r, er)] for r, er in zip(ids, empty)])
    assert got.dtype == np.uint16 and np.array_equal(got, want)
    assert not segment_values(ids, empty, {}).any()
