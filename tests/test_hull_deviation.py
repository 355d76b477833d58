"""Hull deviation (stages/objects/hull_deviation.py) and hull tightening
(``convex_decomposition.tighten_hulls``) on shapes whose answer is known, and on pybullet's
concave real meshes (mug, duck)."""

from pathlib import Path

import numpy as np
import pybullet_data
import pytest
import trimesh

from homegrasp.pipeline.io.meshes import read_obj_pieces
from homegrasp.stages.objects.convex_decomposition import tighten_hulls
from homegrasp.stages.objects.hull_deviation import hull_deviation, outward_deviation
from homegrasp.stages.objects.mesh_cleaning import clean_mesh, load_mesh_file

PB = Path(pybullet_data.getDataPath())

A, H, TAU = 0.04, 0.02, 0.002  # L notch size, L height, threshold (m)


def _rng(seed=0):
    return np.random.Generator(np.random.PCG64(seed))


def _l_shape():
    """The L [0,2a]x[0,a] ∪ [0,a]x[0,2a] extruded over [0,h], and its two boxes."""
    box_a = trimesh.creation.box((2 * A, A, H), trimesh.transformations.translation_matrix((A, A / 2, H / 2)))
    box_b = trimesh.creation.box((A, 2 * A, H), trimesh.transformations.translation_matrix((A / 2, A, H / 2)))
    return trimesh.boolean.union([box_a, box_b], engine="manifold"), box_a


def _l_share_above(s):
    """Analytic share of the L's hull surface farther than s (≤ a/2) from the L: the diagonal
    face (area √2 a h, distance a·min(t, 1-t) uniform on [0, a/2]) and the two triangles
    {x, y ≥ a, x + y ≤ 3a} of top and bottom (area a²/2 each, P(d > s) = (1 - 2s/a)²)
    over the hull's area 7a² + (6 + √2) a h."""
    u = 1 - 2 * s / A
    return (np.sqrt(2) * A * H * u + A * A * u * u) / (7 * A * A + (6 + np.sqrt(2)) * A * H)


def test_cube_covered_by_itself_deviates_zero():
    cube = trimesh.creation.box((0.05, 0.05, 0.05))
    d = hull_deviation(cube.vertices, cube.faces, [cube.vertices], _rng())
    assert d.max_m < 1e-9 and d.p99_m < 1e-9 and d.share_above == 0.0
    assert d.n_hulls == 1 and d.n_points == 4000 and d.signed


def test_l_shape_under_one_hull_matches_the_analytic_values():
    l_mesh, _ = _l_shape()
    d = hull_deviation(l_mesh.vertices, l_mesh.faces, [l_mesh.vertices], _rng(), n_points=20000)
    assert 0.97 * A / 2 <= d.max_m <= A / 2 + 1e-9  # the diagonal's midpoint and the triangle's far corner: a/2
    assert abs(d.share_above - _l_share_above(TAU)) < 0.01, (d.share_above, _l_share_above(TAU))
    p99 = A / 2 * (1 - np.roots([A * A, np.sqrt(2) * A * H, -0.01 * (7 * A * A + (6 + np.sqrt(2)) * A * H)]).max())
    assert abs(d.p99_m - p99) < 0.0005, (d.p99_m, p99)


def test_points_inside_another_hull_are_not_counted():
    """The L's hull plus one of its own boxes (inside the hull): the union is still the hull,
    so the share above 2 mm stays the hull's; counting the box's faces would dilute it."""
    l_mesh, box_a = _l_shape()
    d = hull_deviation(l_mesh.vertices, l_mesh.faces, [l_mesh.vertices, box_a.vertices], _rng(), n_points=20000)
    assert d.n_hulls == 2
    assert abs(d.share_above - _l_share_above(TAU)) < 0.01
    assert d.n_points < 20000 * 0.75  # the box's faces (~1/3 of the area) lie inside the hull, except those on it


def test_a_face_between_two_hulls_is_inside_the_union():
    """The L's hull cut at x = a into a box and a trapezoid: the same union, so the same
    share above 2 mm; the cut face (inside the union where y < a) must not count."""
    l_mesh, _ = _l_shape()
    left = trimesh.creation.box((A, 2 * A, H), trimesh.transformations.translation_matrix((A / 2, A, H / 2)))
    quad = np.array([[A, 0], [2 * A, 0], [2 * A, A], [A, 2 * A]])
    right = np.concatenate([np.column_stack([quad, np.full(4, z)]) for z in (0.0, H)])
    d = hull_deviation(l_mesh.vertices, l_mesh.faces, [left.vertices, right], _rng(), n_points=20000)
    assert abs(d.share_above - _l_share_above(TAU)) < 0.01, d
    assert 0.97 * A / 2 <= d.max_m <= A / 2 + 1e-9


def test_exact_pieces_deviate_zero_and_the_draw_is_reproducible():
    l_mesh, box_a = _l_shape()
    box_b = trimesh.creation.box((A, A, H), trimesh.transformations.translation_matrix((A / 2, 1.5 * A, H / 2)))
    d = hull_deviation(l_mesh.vertices, l_mesh.faces, [box_a.vertices, box_b.vertices], _rng())
    assert d.max_m < 1e-6
    a, _ = outward_deviation(l_mesh.vertices, l_mesh.faces, [l_mesh.vertices], _rng(3))
    b, _ = outward_deviation(l_mesh.vertices, l_mesh.faces, [l_mesh.vertices], _rng(3))
    assert np.array_equal(a, b)


def _pybullet(visual: str, pieces: str, scale: float):
    mesh, _ = clean_mesh(load_mesh_file(PB / visual), require_watertight=False)
    return trimesh.Trimesh(mesh.vertices * scale, mesh.faces, process=False), \
        [p * scale for p in read_obj_pieces(PB / pieces)]


def test_pybullet_vhacd_pieces_stand_out_of_the_duck_and_fill_the_mug():
    """The V-HACD pieces pybullet ships: the duck's 5 round its concavities by a few mm
    (the visual mesh is a closed solid: signed), the mug's fill most of the cup (its
    handle is open: unsigned, an upper bound) -- the cavity is 65 mm wide."""
    duck, duck_pieces = _pybullet("duck.obj", "duck_vhacd.obj", 0.05)
    d = hull_deviation(duck.vertices, duck.faces, duck_pieces, _rng())
    assert d.signed and d.n_hulls == 5
    assert 0.003 < d.p99_m < 0.006 and d.share_above > 0.02, d
    mug, mug_pieces = _pybullet("objects/mug.obj", "objects/mug_col.obj", 1.0)
    m = hull_deviation(mug.vertices, mug.faces, mug_pieces, _rng())
    assert not m.signed and m.n_hulls == len(mug_pieces)
    assert m.max_m > 0.02 and m.p99_m > 0.01, m


def test_hulls_that_overhang_the_l_are_cut_back_to_its_arms():
    """Two boxes covering the L, each standing out of it (one 20 mm past the end of its arm,
    one 10 mm above and below the L and 20 mm past its arm): conv(L ∩ box) is exactly the
    arm, so the tightened hulls deviate 0 with the arms' volumes; the L's own hull (one
    piece over the notch) holds the L, so it stays as it is (a/2 over the notch)."""
    l_mesh, _ = _l_shape()
    over_a = trimesh.creation.box((2.5 * A, A, H), trimesh.transformations.translation_matrix((1.25 * A, A / 2, H / 2)))
    over_b = trimesh.creation.box((A, 2.5 * A, H + 0.02), trimesh.transformations.translation_matrix((A / 2, 1.25 * A, H / 2)))
    hulls = [over_a.vertices, over_b.vertices]
    before = hull_deviation(l_mesh.vertices, l_mesh.faces, hulls, _rng())
    assert before.max_m > 0.019, before
    tight = tighten_hulls(l_mesh, hulls)
    assert len(tight) == 2
    for h, (lo, hi) in zip(tight, [((0, 0, 0), (2 * A, A, H)), ((0, 0, 0), (A, 2 * A, H))]):
        assert np.allclose(h.min(axis=0), lo, atol=1e-7) and np.allclose(h.max(axis=0), hi, atol=1e-7), h
        assert trimesh.convex.convex_hull(h).volume == pytest.approx(np.prod(np.subtract(hi, lo)), rel=1e-5)
    after = hull_deviation(l_mesh.vertices, l_mesh.faces, tight, _rng())
    assert after.max_m < 1e-6, after
    one = tighten_hulls(l_mesh, [l_mesh.vertices])
    assert len(one) == 1 and trimesh.convex.convex_hull(one[0]).volume == pytest.approx(l_mesh.convex_hull.volume, rel=1e-5)
    # a hull beside the L holds none of it: dropped
    assert tighten_hulls(l_mesh, [l_mesh.vertices + [0.2, 0, 0], l_mesh.vertices])[0].shape == one[0].shape
