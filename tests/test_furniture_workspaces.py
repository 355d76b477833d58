"""Mesh-only workspace extraction against the procedural generators' ground truth."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from homegrasp.schemas.config.furniture import FurnitureConfig
from homegrasp.stages.furniture import procedural_furniture as pf
from homegrasp.stages.furniture.workspaces import extract_workspaces

CFG = FurnitureConfig()


def _extract(vertices, faces):
    return extract_workspaces(vertices, faces, normal_tolerance_rad=CFG.normal_tolerance_rad,
                              min_area=CFG.min_workspace_area_m2, min_width=CFG.min_workspace_width_m,
                              min_headroom=CFG.min_headroom_m, ray_spacing=CFG.headroom_ray_spacing_m,
                              min_headroom_fraction=CFG.min_headroom_fraction, height_tol=CFG.height_merge_tol_m)


def _rng(seed: int) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(seed))


@pytest.mark.parametrize("name", sorted(pf.GENERATORS))
def test_extraction_matches_ground_truth(name):
    for seed in range(4):
        unit = pf.GENERATORS[name](_rng(seed))
        mesh = pf.boxes_mesh(unit.box_sizes, unit.box_centers)
        kept, _ = _extract(mesh.vertices, mesh.faces)
        truth = sorted(round(s.height, 4) for s in unit.supports)
        got = sorted(round(r.height, 4) for r in kept)
        assert got == truth, (name, seed, unit.params)
        # Each extracted region lies on one ground-truth board (its centre is inside that board's rectangle).
        for r in kept:
            c = r.polygon.representative_point()
            assert any(abs(s.height - r.height) < 1e-4 and s.xmin - 1e-6 <= c.x <= s.xmax + 1e-6
                       and s.ymin - 1e-6 <= c.y <= s.ymax + 1e-6 for s in unit.supports)
        assert unit.height <= 2.2


def test_bookshelf_top_kept_only_when_open_above():
    unit = pf.bookshelf(_rng(3))
    mesh = pf.boxes_mesh(unit.box_sizes, unit.box_centers)
    kept, _ = _extract(mesh.vertices, mesh.faces)
    top = unit.height
    assert any(abs(r.height - top) < 1e-6 for r in kept)
    # A cover board 3 cm above the top (on thin posts): the top loses its headroom.
    W, D = unit.params["width"], unit.params["depth"]
    sizes = np.vstack([unit.box_sizes, [[W, D, 0.02], [0.02, 0.02, 0.03], [0.02, 0.02, 0.03]]])
    centres = np.vstack([unit.box_centers, [[0, 0, top + 0.04], [-W / 2 + 0.01, 0, top + 0.015],
                                            [W / 2 - 0.01, 0, top + 0.015]]])
    covered = pf.boxes_mesh(sizes, centres)
    kept2, dropped2 = _extract(covered.vertices, covered.faces)
    assert not any(abs(r.height - top) < 1e-6 for r in kept2)
    assert any(abs(r.height - top) < 1e-6 and r.reason == "headroom" for r in dropped2)
    # The cover's own top is open above and becomes the new top workspace; the rest is unchanged.
    assert sorted(round(r.height, 4) for r in kept2 if r.height < top - 1e-3) == sorted(
        round(r.height, 4) for r in kept if r.height < top - 1e-3)


def test_undersides_never_workspaces():
    # A board floating in the air: only its top is a workspace, the underside (normal -z) never.
    board = trimesh.creation.box(extents=(0.8, 0.4, 0.03), transform=trimesh.transformations.translation_matrix((0, 0, 0.5)))
    kept, dropped = _extract(board.vertices, board.faces)
    assert [round(r.height, 4) for r in kept] == [0.515]
    assert not dropped
    # Inside-out (inverted winding): the underside now claims +z but has no headroom (3 cm board).
    flipped = board.copy()
    flipped.invert()
    kept, dropped = _extract(flipped.vertices, flipped.faces)
    assert kept == [] and [d.reason for d in dropped] == ["headroom"]


def test_rims_and_small_regions_dropped():
    # A tray: a base with 1 cm wide rims; the rim tops are too narrow, a tiny block top too small.
    parts = [((0.6, 1.2, 0.02), (0, 0, 0.41)), ((0.01, 1.2, 0.04), (-0.295, 0, 0.44)),
             ((0.01, 1.2, 0.04), (0.295, 0, 0.44)), ((0.05, 0.05, 0.4), (0, 0, 0.2)), ((0.05, 0.05, 0.05), (0.5, 0.5, 0.025))]
    sizes, centres = np.array([p[0] for p in parts]), np.array([p[1] for p in parts])
    mesh = pf.boxes_mesh(sizes, centres)
    kept, dropped = _extract(mesh.vertices, mesh.faces)
    assert [round(r.height, 4) for r in kept] == [0.42]
    reasons = {(round(d.height, 3), d.reason) for d in dropped}
    assert (0.46, "narrow") in reasons and (0.05, "area") in reasons
