"""The bad-input corpus: every broken object is rejected with its specific reason through
the real engine, and the good objects of the same set still complete (a repairable
non-manifold solid among them, with its repair in the record's notes)."""


import numpy as np
import pytest
import trimesh
from mesh_inputs import write_meshes

from homegrasp.pipeline.store import open_store
from homegrasp.schemas.config import load_config

from stage_runs import run_stages_for_test


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    base = tmp_path_factory.mktemp("corpus")
    cube = trimesh.creation.box((0.05, 0.05, 0.05))
    nan = cube.vertices.copy()
    nan[0] = [np.nan, 0.0, np.inf]
    flat = cube.vertices.copy()
    flat[:, 2] = 0.0
    # two cubes glued along one edge: that edge bounds four faces (non-manifold shells)
    c2 = trimesh.creation.box((0.05, 0.05, 0.05))
    c2.apply_translation((0.05, 0.05, 0.0))
    both = trimesh.util.concatenate([cube, c2])
    both.merge_vertices()
    # three open sheets hinged on one edge: non-manifold and enclosing nothing (no repair)
    hinge = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.05]]
    pages = [[0.05 * np.cos(a), 0.05 * np.sin(a), z] for a in (0.0, 2.1, 4.2) for z in (0.0, 0.05)]
    sheets = [[0, 2 + 2 * k, 3 + 2 * k] for k in range(3)] + [[0, 3 + 2 * k, 1] for k in range(3)]
    root = write_meshes(base / "set", {
        "good": cube, "nan": (nan, cube.faces), "flat": (flat, cube.faces), "nonmanifold": both,
        "sheets": (np.array(hinge + pages), sheets),
        "mm_as_m": trimesh.creation.box((70.0, 40.0, 30.0)),  # a 70 mm box written in mm, declared as metres
        "huge": trimesh.creation.icosphere(2, radius=50.0)})
    (root / "empty.obj").write_bytes(b"")
    (root / "junk.stl").write_bytes(np.random.Generator(np.random.PCG64(7)).bytes(4096))
    write_meshes(base, {"outside": cube})
    manifest = root / "corpus.yaml"
    manifest.write_text("""name: corpus
source:
  kind: files
  files:
    good: good.obj
    empty: empty.obj
    junk: junk.stl
    nan: nan.obj
    flat: flat.obj
    nonmanifold: nonmanifold.obj
    sheets: sheets.obj
    mm_as_m: mm_as_m.obj
    huge: huge.obj
    missing: missing.obj
    escape: ../outside.obj
""")
    return manifest


EXPECTED = {
    "empty": "empty file",
    "junk": ("unreadable mesh", "no geometry"),
    "nan": "non-finite vertices",
    "flat": "zero volume",
    "sheets": "non-manifold",
    "mm_as_m": "too large",
    "huge": "too large",
    "missing": "source file missing",
    "escape": "source path escapes the manifest root",
}


@pytest.mark.slow
def test_bad_inputs_rejected_with_specific_reasons(corpus, tmp_path):
    cfg = load_config("tiny", overrides={"objects": {"sets": [str(corpus)], "max_per_set": None},
                                         "grasps": {"target_count": 10, "max_attempts": 200}})
    root = tmp_path / "ds"
    report = run_stages_for_test(root, cfg, stages=["objects.prepare", "objects.grasps"])
    store = open_store(root)
    failures = store.failures("objects.prepare")
    reasons = {key.split("--", 1)[1]: rec for key, rec in failures.items()}
    assert set(reasons) == set(EXPECTED)
    for name, expected in EXPECTED.items():
        rec = reasons[name]
        assert rec.kind == "rejected", (name, rec.kind, rec.message)
        prefixes = expected if isinstance(expected, tuple) else (expected,)
        assert rec.message.startswith(prefixes), (name, rec.message)
    assert "70" in reasons["mm_as_m"].message and "100" in reasons["huge"].message
    assert "no closed shell" in reasons["sheets"].message
    assert store.committed_keys("objects.prepare") == ["corpus--good", "corpus--nonmanifold"]
    assert store.committed_keys("objects.grasps") == ["corpus--good", "corpus--nonmanifold"]
    from homegrasp.pipeline.io.objects import read_object

    rec = read_object(store.unit_dir("objects.prepare", "corpus--nonmanifold"))
    assert rec.watertight and any(n.startswith("repaired: non-manifold (1 edges") for n in rec.notes), rec.notes
    assert abs(rec.volume_m3 / (2 * 0.05**3) - 1) < 0.01
    assert report.failed == 2 * len(EXPECTED)  # downstream grasp units are rejected as well
