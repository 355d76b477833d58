"""Seeded scenes for the grasp-test benchmark and tests, built from the real stages.

1. ``build_dataset``: a temporary dataset root made by the real engine
   (``objects.prepare``, ``objects.grasps`` with ε_FC-scored antipodal grasps,
   ``furniture.annotate`` with procedural tables and shelves), sized by
   ``BENCH_OVERRIDES``.
2. ``open_dataset``: the split's inputs exactly as a ``scenes.simulate`` unit reads
   them (``pipeline.testing.committed_inputs`` + ``stages.scene_simulation.split_inputs``).
3. ``build_scene``: one scene through the scene stage's own code: ``furniture_site``
   of a furniture unit of the wanted category, ``scene_drop.drop_objects``, then each
   settled instance's sampled grasps drawn without replacement and moved by its drop
   scale and settled pose (``scene_simulation.instance_grasps``).

``mesh_manifests`` writes the object-set manifests of the mesh benchmark (asymmetric
meshes: pybullet duck, teddy, bunny, torus, mug, procedural mugs, OCRTOC scans when
``../shared/data`` is present) into a temporary directory.

``box_furniture`` writes a static box unit with the furniture stage's own writers,
for tests that need a cheap hand-made obstacle. All randomness comes from the
caller's ``np.random.Generator``; everything is written under caller-given
temporary directories.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from homegrasp.schemas.config import HomegraspConfig, load_config
from homegrasp.stages.scenes.scene_simulation import SplitInputs
from homegrasp.stages.sim.scene_model import FurnitureModel, SettledScene

DATA_STAGES = ["objects.prepare", "objects.grasps", "furniture.annotate"]

# The benchmark's dataset: built-in objects (unions of convex parts, no CoACD) and a few
# procedural tables and shelves (split 70/15/15 per category: 3 + 3 train units).
BENCH_OVERRIDES: dict = {
    "objects": {"sets": ["procedural-household", "blocks"], "max_per_set": 12},
    "grasps": {"target_count": 60},
    "furniture": {"n_tables": 4, "n_shelves": 4},
}


# Asymmetric mesh objects (issue 9): pybullet_data's duck, teddy, bunny, torus and mug, the
# procedural mugs, and the OCRTOC scans of ../shared/data/objects/ocrtoc when present.
# Every object is in the train split (the benchmark tests grasps, it trains nothing).
REPO = Path(__file__).resolve().parents[1]
OCRTOC_DIR = REPO.parent / "shared" / "data" / "objects" / "ocrtoc"
_ALL_TRAIN = {"rule": "hash", "fractions": [1.0, 0.0, 0.0]}
_HOUSEHOLD_KINDS_BUT_MUG = ["*-box", "*-can", "*-bottle", "*-cup", "*-bowl", "*-plate", "*-tube", "*-tool"]


def mesh_manifests(directory: Path, ocrtoc_dir: Path | None = OCRTOC_DIR) -> list[str]:
    """Write the object-set manifests of the mesh benchmark into ``directory`` (as
    ``object_sets/README.md`` describes user manifests) and return their paths.
    The OCRTOC set is left out when ``ocrtoc_dir`` is None or missing."""
    from homegrasp.object_sets import write_set_manifests

    sets = {
        "bench-pybullet": {
            "name": "bench-pybullet",
            "source": {"kind": "pybullet_data", "files": {"duck": "duck_vhacd.urdf", "teddy": "teddy_vhacd.urdf",
                                                         "bunny": "bunny.obj", "torus": "torus/torus_textured.obj",
                                                         "mug": "objects/mug.urdf"}},
            "scale": {"rule": "factor", "factor": 1.0, "factors": {"bunny": 0.06, "torus": 0.06}},
            "mass": {"rule": "density", "density": 400.0},
            "split": _ALL_TRAIN,
        },
        "bench-mugs": {
            "name": "bench-mugs",
            "source": {"kind": "builtin", "generator": "procedural-household", "count": 90},
            "exclude": _HOUSEHOLD_KINDS_BUT_MUG,
            "mass": {"rule": "density", "density": 500.0},
            "split": _ALL_TRAIN,
        },
    }
    if ocrtoc_dir is not None and Path(ocrtoc_dir).is_dir():
        sets["bench-ocrtoc"] = {
            "name": "bench-ocrtoc",
            "root": str(Path(ocrtoc_dir).resolve()),  # resolved at run time, never written into the repo
            "source": {"kind": "dir", "glob": "*/model.urdf", "name_from": "parent"},
            "scale": {"rule": "keep"},
            "mass": {"rule": "density", "density": 400.0},
            "split": _ALL_TRAIN,
        }
    return write_set_manifests(directory, sets)


def mesh_overrides(manifests: list[str]) -> dict:
    """``BENCH_OVERRIDES`` with the mesh object sets of ``mesh_manifests``."""
    return BENCH_OVERRIDES | {"objects": {"sets": list(manifests), "max_per_set": 40}}


def bench_config(overrides: dict | None = None) -> HomegraspConfig:
    """``load_config("default", overrides=...)``; default overrides: ``BENCH_OVERRIDES``."""
    return load_config("default", overrides=BENCH_OVERRIDES if overrides is None else overrides)


def build_dataset(root: Path, config: HomegraspConfig, workers: int = 2) -> dict:
    """Run ``DATA_STAGES`` on ``root`` with the real engine; returns a small summary.
    Raises RuntimeError if any unit failed (the benchmark must not silently shrink)."""
    from homegrasp.pipeline.testing import run_stages_for_test
    from homegrasp.registry import REGISTRY

    t0 = time.perf_counter()
    report = run_stages_for_test(root, config, stages=DATA_STAGES, workers=workers, registry=REGISTRY)
    if report.failed:
        raise RuntimeError(f"{report.failed} dataset units failed: "
                           + ", ".join(f"{s.name}: {s.failed}" for s in report.stages if s.failed))
    return {"seconds": round(time.perf_counter() - t0, 1),
            "units": {s.name: s.total for s in report.stages}}


@dataclass
class BenchDataset:
    """One split of a committed dataset root, as the scene stage sees it."""

    config: HomegraspConfig
    inputs: SplitInputs
    by_category: dict[str, list[tuple[str, Path]]] = field(default_factory=dict)  # category -> [(key, unit dir)]


def open_dataset(root: Path, config: HomegraspConfig, split: str = "train") -> BenchDataset:
    from homegrasp.pipeline.io.furniture import read_annotation
    from homegrasp.pipeline.testing import committed_inputs
    from homegrasp.registry import REGISTRY
    from homegrasp.stages.scenes.scene_simulation import NAME, split_inputs

    inputs = split_inputs(committed_inputs(root, config, NAME, registry=REGISTRY), split)
    by_category: dict[str, list[tuple[str, Path]]] = {}
    for key, unit in inputs.furniture:
        ann = read_annotation(unit)
        if ann.workspaces:
            by_category.setdefault(ann.category, []).append((key, unit))
    return BenchDataset(config=config, inputs=inputs, by_category=by_category)


@dataclass
class BenchScene:
    scene: SettledScene
    grasps: dict[int, tuple[np.ndarray, np.ndarray]]  # instance -> (T_world_tcp (n,4,4), width (n,))
    picks: dict[int, np.ndarray]                       # instance -> rows of its object's grasp table
    category: str
    furniture_key: str
    lambda_o: float
    drop_cpu_s: float


def build_scene(data: BenchDataset, index: int, category: str, rng: np.random.Generator,
                n_objects: float | None = None, grasps_per_object: int = 4) -> BenchScene:
    """Scene ``index`` on a furniture unit of ``category`` drawn from ``rng``.

    ``n_objects``: the Poisson mean of the drop (None or <= 0: the unit's own λ_o).
    Each instance gets min(``grasps_per_object``, N) of its object's sampled grasps.
    """
    from homegrasp.pipeline.io.furniture import read_annotation
    from homegrasp.stages.scenes.scene_drop import DropWorld, drop_objects
    from homegrasp.stages.scenes.scene_simulation import furniture_site, instance_grasps

    units = data.by_category.get(category)
    if not units:
        raise ValueError(f"the dataset has no {category!r} unit with a workspace")
    key, unit_dir = units[int(rng.integers(len(units)))]
    site = furniture_site(read_annotation(unit_dir), unit_dir)
    lam = site.lambda_o if n_objects is None or n_objects <= 0 else float(n_objects)
    cfg = data.config.scenes
    t0 = time.process_time()
    with DropWorld(site.model, cfg.drop) as dw:
        drop = drop_objects(dw, f"bench-{index:04d}", site.model, lam, data.inputs.objects, site.sample_position,
                            site.contains, cfg.drop, rng)
    drop_cpu = time.process_time() - t0
    grasps, picks = {}, {}
    for obj in drop.scene.objects:
        drawn = instance_grasps(data.inputs.grasps(obj.object_id), obj, grasps_per_object, rng)
        if len(drawn.pick):
            grasps[obj.instance] = (drawn.T_world_tcp, drawn.width)
            picks[obj.instance] = drawn.pick
    return BenchScene(scene=drop.scene, grasps=grasps, picks=picks, category=category, furniture_key=key,
                      lambda_o=lam, drop_cpu_s=drop_cpu)


def box_furniture(unit_dir: Path, name: str, sizes: np.ndarray, centers: np.ndarray) -> FurnitureModel:
    """A static unit of axis-aligned boxes ((B, 3) sizes and centres, m), written like a
    procedural ``furniture.annotate`` unit (``furniture.urdf`` + ``visual.obj``), no walls."""
    from homegrasp.pipeline.io import furniture as fio
    from homegrasp.pipeline.io.meshes import write_obj
    from homegrasp.schemas.furniture import AnnotationFiles
    from homegrasp.stages.furniture.furniture_annotation import box_arrays, boxes_to_specs
    from homegrasp.stages.furniture.procedural_furniture import boxes_mesh

    unit_dir = Path(unit_dir)
    unit_dir.mkdir(parents=True, exist_ok=True)
    files = AnnotationFiles()
    boxes = boxes_to_specs(np.asarray(sizes, dtype=np.float64), np.asarray(centers, dtype=np.float64))
    mesh = boxes_mesh(np.asarray(sizes, dtype=np.float64), np.asarray(centers, dtype=np.float64))
    write_obj(unit_dir / files.visual, [(mesh.vertices, mesh.faces)], float_format=fio.FURNITURE_OBJ_FORMAT)
    fio.write_furniture_urdf(unit_dir / files.urdf, name, files.visual, boxes, ())
    box_sizes, T = box_arrays(boxes)
    return FurnitureModel(furniture_id=name, urdf_path=unit_dir / files.urdf, box_sizes=box_sizes, T_world_box=T,
                          wall_box_mask=np.zeros(len(boxes), dtype=bool))
