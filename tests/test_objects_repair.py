"""Repair before rejection: closed solids with 1-3 edges shared by more than two faces are
prepared through the real engine with their enclosed volume kept (within 1 %), every
repair is in the record's notes and shown by ``homegrasp status``; the voxel last resort
keeps the volume within its bound; what cannot be a solid is still rejected."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh
from typer.testing import CliRunner

from homegrasp.pipeline.io.objects import read_object
from homegrasp.pipeline.stage import UnitRejected
from homegrasp.pipeline.store import open_store
from homegrasp.schemas.config import load_config
from homegrasp.stages.objects.mesh_cleaning import clean_mesh, nonmanifold_edges, repair_nonmanifold

from stage_runs import run_stages_for_test

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def _box(lo, hi) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(hi - lo, trimesh.transformations.translation_matrix((lo + hi) / 2))


def _merged(parts) -> trimesh.Trimesh:
    m = trimesh.util.concatenate(parts)
    m.merge_vertices()
    return m


def _with_fins(box: trimesh.Trimesh, n: int) -> trimesh.Trimesh:
    """``box`` plus one triangular fin hinged on each of ``n`` of its vertical edges."""
    v, f = np.asarray(box.vertices), np.asarray(box.faces)
    lo, hi = v.min(0), v.max(0)
    verts, faces = list(v), list(f)
    for corner in [(lo[0], lo[1]), (hi[0], lo[1]), (hi[0], hi[1])][:n]:
        a, b = [int(np.flatnonzero(np.all(np.isclose(v, [corner[0], corner[1], z]), axis=1))[0]) for z in (lo[2], hi[2])]
        out = np.array([corner[0] - 0.01 if corner[0] == lo[0] else corner[0] + 0.01, corner[1] - 0.012,
                        (lo[2] + hi[2]) / 2])
        verts.append(out)
        faces.append([a, b, len(verts) - 1])
    return trimesh.Trimesh(np.array(verts), np.array(faces), process=False)


def _solids() -> dict[str, tuple[trimesh.Trimesh, float, int]]:
    """name -> (mesh, true enclosed volume m^3, non-manifold edges). Unequal boxes: no symmetry hides an error."""
    a = _box((0, 0, 0), (0.06, 0.04, 0.03))
    b = _box((0.06, 0.04, 0.0), (0.10, 0.07, 0.03))  # shares the edge x=0.06, y=0.04 with a
    vol_a, vol_b = 0.06 * 0.04 * 0.03, 0.04 * 0.03 * 0.03
    return {"edge_pair": (_merged([a, b]), vol_a + vol_b, 1),
            "one_fin": (_with_fins(a, 1), vol_a, 1),
            "three_fins": (_with_fins(a, 3), vol_a, 3),
            "pair_and_fin": (_with_fins(_merged([a, b]), 1), vol_a + vol_b, 2)}


def _obj_text(m: trimesh.Trimesh) -> str:
    return "\n".join([*(f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in m.vertices),
                      *(f"f {i + 1} {j + 1} {k + 1}" for i, j, k in m.faces)]) + "\n"


def test_solids_have_the_bad_edges_they_claim():
    for name, (mesh, _, n_bad) in _solids().items():
        edges = np.sort(np.asarray(mesh.edges), axis=1)
        _, counts = np.unique(edges, axis=0, return_counts=True)
        assert len(nonmanifold_edges(mesh.faces)) == n_bad == int((counts > 2).sum()), name
        assert int(counts.max()) >= 3, name


@pytest.fixture(scope="module")
def repaired_root(tmp_path_factory):
    base = tmp_path_factory.mktemp("repair")
    (base / "set").mkdir()
    solids = _solids()
    for name, (mesh, _, _) in solids.items():
        (base / "set" / f"{name}.obj").write_text(_obj_text(mesh))
    (base / "set" / "repair.yaml").write_text("name: repair\nsource: {kind: dir, glob: '*.obj', name_from: stem}\n"
                                              "mass: {rule: density, density: 1000.0}\n")
    cfg = load_config("tiny", overrides={"objects": {"sets": [str(base / "set" / "repair.yaml")], "max_per_set": None}})
    root = base / "ds"
    report = run_stages_for_test(root, cfg, stages=["objects.prepare"])
    return root, solids, report


def test_nonmanifold_solids_are_prepared_with_their_volume(repaired_root):
    root, solids, report = repaired_root
    store = open_store(root)
    assert report.failed == 0, store.failures("objects.prepare")
    assert store.committed_keys("objects.prepare") == sorted(f"repair--{n}" for n in solids)
    for name, (_, volume, n_bad) in solids.items():
        rec = read_object(store.unit_dir("objects.prepare", f"repair--{name}"))
        assert rec.watertight, name
        assert abs(rec.volume_m3 / volume - 1.0) < 0.01, (name, rec.volume_m3, volume)
        assert abs(rec.mass_kg - 1000.0 * rec.volume_m3) < 1e-9
        assert any(n.startswith(f"repaired: non-manifold ({n_bad} edges") for n in rec.notes), rec.notes
        if "fin" in name:
            assert any("open sheets/fins" in n for n in rec.notes), rec.notes
        # the prepared mesh on disk is a closed 2-manifold solid of that volume
        disk = trimesh.load(store.unit_dir("objects.prepare", f"repair--{name}") / "visual.obj", process=False)
        edges = np.sort(np.asarray(disk.edges), axis=1)
        _, counts = np.unique(edges, axis=0, return_counts=True)
        assert set(counts.tolist()) == {2}, name
        assert abs(disk.volume / volume - 1.0) < 0.01


def test_status_shows_the_repairs(repaired_root):
    from homegrasp.cli.app import app

    root, solids, _ = repaired_root
    res = CliRunner().invoke(app, ["status", str(root)])
    assert res.exit_code == 0, res.output
    assert f"repaired {len(solids)}" in res.output
    assert "repair--edge_pair: repaired: non-manifold (1 edges" in res.output


@pytest.mark.slow
def test_voxel_last_resort_keeps_the_volume():
    """One shell touching itself along an edge (separating at it leaves no closed shell):
    only the voxel re-mesh repairs it, within the 2 % bound."""
    s = 0.04
    cubes = [_box(np.array(c) * s, (np.array(c) + 1) * s) for c in [(0, 0, 0), (1, 1, 0), (0, 0, 1), (1, 0, 1), (1, 1, 1)]]
    solid = trimesh.boolean.union(cubes, engine="manifold")
    pinched = trimesh.Trimesh(np.round(np.asarray(solid.vertices, dtype=np.float64), 9), solid.faces, process=False)
    pinched.merge_vertices()
    assert len(nonmanifold_edges(pinched.faces)) == 1
    mesh, notes = clean_mesh(pinched, max_voxel_volume_change=0.02)
    assert mesh.is_watertight and len(nonmanifold_edges(mesh.faces)) == 0
    assert abs(mesh.volume / (5 * s**3) - 1.0) <= 0.02
    assert any("voxel re-meshed" in n for n in notes), notes
    with pytest.raises(UnitRejected, match="non-manifold: 1 edges.*repair failed.*32 voxels.*limit 0.01 %"):
        repair_nonmanifold(pinched, max_voxel_volume_change=0.0001, voxel_cells=(32,))


def test_collada_object_in_millimetres_y_up(tmp_path):
    """An object COLLADA file is read in the units and up axis its <asset> declares (the
    torus is asymmetric along the up axis once offset, so a wrong rotation shows)."""
    import re

    from homegrasp.stages.objects.mesh_cleaning import load_mesh_file

    torus = trimesh.creation.torus(0.04, 0.012)
    torus.apply_translation((0.01, 0.02, 0.05))  # z-up, metres
    v = np.asarray(torus.vertices) * 1000.0
    v = np.stack([v[:, 0], v[:, 2], -v[:, 1]], axis=1)  # written Y-up: (x, y, z)_zup -> (x, z, -y)
    text = trimesh.exchange.dae.export_collada(trimesh.Trimesh(v, torus.faces, process=False))
    text = text.decode() if isinstance(text, bytes) else text
    text = re.sub(r"<up_axis>\w+</up_axis>", '<unit name="millimeter" meter="0.001"/><up_axis>Y_UP</up_axis>', text)
    (tmp_path / "torus.dae").write_text(text)
    mesh = load_mesh_file(tmp_path / "torus.dae")
    np.testing.assert_allclose(mesh.bounds, torus.bounds, atol=1e-9)


def test_inconsistent_winding_and_a_small_hole_are_repaired_and_noted():
    box = _box((0, 0, 0), (0.06, 0.04, 0.03))
    f = np.asarray(box.faces).copy()
    f[[0, 5]] = f[[0, 5]][:, ::-1]  # two faces wound inwards
    mesh, notes = clean_mesh(trimesh.Trimesh(box.vertices, f[:-1], process=False))  # and one face missing
    assert mesh.is_watertight and abs(mesh.volume / (0.06 * 0.04 * 0.03) - 1) < 1e-9
    assert "filled holes" in notes and any(n.startswith("repaired: winding made consistent") for n in notes), notes


def test_smallest_feature_of_a_plate_is_its_thickness():
    from homegrasp.stages.objects.mesh_cleaning import VOXEL_MAX_CELLS, smallest_feature_m, voxel_cells_for

    plate = trimesh.creation.box((0.1, 0.1, 0.004))
    assert smallest_feature_m(plate) == pytest.approx(0.004, abs=1e-5)  # rays start 1 µm inside
    assert voxel_cells_for(plate) == (64, 128)  # 2 voxels across 4 mm need only 50 cells across 100 mm
    foil = trimesh.creation.box((0.2, 0.1, 0.001))
    assert voxel_cells_for(foil) == (64, 128, min(400, VOXEL_MAX_CELLS))


@pytest.mark.slow
@pytest.mark.skipif(not (DATA / "objects" / "ocrtoc" / "book_1").is_dir(), reason="shared dev meshes not present")
def test_book_voxel_resolution_from_its_smallest_feature():
    """OCRTOC book_1: 20 non-manifold edges, no closed shells; 128 voxels change the volume
    by -6 %, the 2.5 mm cover asks for ~220 voxels across, within 2 %."""
    from homegrasp.stages.objects.mesh_cleaning import load_mesh_file

    mesh, notes = clean_mesh(load_mesh_file(DATA / "objects" / "ocrtoc" / "book_1" / "textured.obj"))
    assert mesh.is_watertight
    voxel = [n for n in notes if "voxel re-meshed" in n]
    assert voxel and int(voxel[0].split(" at ")[1].split()[0]) > 128, notes
