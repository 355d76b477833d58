"""Seeded scenes for the grasp-test benchmark and tests: procedural furniture + built-in objects.

Furniture comes from ``stages.procedural_furniture`` (tables and shelves, exact boxes),
objects from ``stages.procedural_objects`` (unions of convex parts), dropped with the
scene engineer's ``stages.scene_drop``. Grasps are simple antipodal pairs found by
casting the inward surface normal through the mesh (a stand-in for the grasp-sampling
stage: the benchmark needs realistic grasp poses, not their ε_FC scores).

Everything is written to a caller-given temporary directory; nothing is copied into
the repository.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from schemas.config.scenes import DropConfig
from stages.procedural_furniture import ProceduralUnit, generate_unit
from stages.procedural_objects import generator_names, make_builtin
from stages.scene_drop import CandidateObject, DropWorld, drop_objects
from stages.scene_model import FurnitureModel, SettledScene

DENSITY_KG_M3 = 400.0  # light household goods; keeps every object liftable with 5 N


def boxes_urdf(name: str, sizes: np.ndarray, centers: np.ndarray) -> str:
    """Static single-link URDF of axis-aligned boxes ((B, 3) sizes and centres, m)."""
    parts = []
    for s, c in zip(sizes, centers):
        geom = f'<geometry><box size="{s[0]:.6f} {s[1]:.6f} {s[2]:.6f}"/></geometry>'
        origin = f'<origin xyz="{c[0]:.6f} {c[1]:.6f} {c[2]:.6f}"/>'
        parts.append(f"<collision>{origin}{geom}</collision><visual>{origin}{geom}</visual>")
    return (f'<?xml version="1.0"?><robot name="{name}"><link name="base"><inertial><mass value="0"/>'
            f'<inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/></inertial>{"".join(parts)}</link></robot>')


def furniture_from_boxes(tmp: Path, name: str, sizes: np.ndarray, centers: np.ndarray) -> FurnitureModel:
    tmp.mkdir(parents=True, exist_ok=True)
    path = tmp / f"{name}.urdf"
    path.write_text(boxes_urdf(name, sizes, centers))
    T = np.eye(4)[None].repeat(len(sizes), axis=0)
    T[:, :3, 3] = centers
    return FurnitureModel(furniture_id=name, urdf_path=path, box_sizes=np.asarray(sizes, dtype=np.float64),
                          T_world_box=T, wall_box_mask=np.zeros(len(sizes), dtype=bool))


def object_candidate(tmp: Path, generator: str, name: str) -> tuple[CandidateObject, trimesh.Trimesh]:
    """A built-in object as a URDF of its convex parts (object frame = centre of mass)."""
    tmp.mkdir(parents=True, exist_ok=True)
    object_id = f"{generator}/{name}"
    mesh, parts = make_builtin(generator, name, object_id)
    com = np.asarray(mesh.center_mass, dtype=np.float64)
    mesh = trimesh.Trimesh(mesh.vertices - com, mesh.faces, process=False)
    hulls = tuple(np.asarray(p, dtype=np.float64) - com for p in parts)
    mass = float(mesh.volume * DENSITY_KG_M3)
    inertia = np.diag(mesh.moment_inertia) * DENSITY_KG_M3  # trimesh: unit density
    stem = name.replace("/", "_")
    cols = []
    for k, h in enumerate(hulls):
        f = tmp / f"{stem}_part{k}.obj"
        trimesh.convex.convex_hull(h).export(f)
        cols.append(f'<collision><geometry><mesh filename="{f.name}"/></geometry></collision>')
    urdf = (f'<?xml version="1.0"?><robot name="{stem}"><link name="base"><inertial><origin xyz="0 0 0"/>'
            f'<mass value="{mass:.6f}"/><inertia ixx="{inertia[0]:.4e}" iyy="{inertia[1]:.4e}" izz="{inertia[2]:.4e}" '
            f'ixy="0" ixz="0" iyz="0"/></inertial>{"".join(cols)}</link></robot>')
    path = tmp / f"{stem}.urdf"
    path.write_text(urdf)
    return CandidateObject(object_id=object_id, urdf_path=path, hulls=hulls, mass_kg=mass), mesh


def antipodal_grasps(mesh: trimesh.Trimesh, n: int, max_width_m: float,
                     rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Antipodal grasps on a mesh (object frame): contact, inward normal ray, exit point.

    Returns T_obj_tcp (m, 4, 4) float64 (x: contact 1 -> contact 2, z: a random
    direction perpendicular to x, TCP at the midpoint) and widths (m,) float64 (m),
    at most ``n`` grasps with width <= ``max_width_m``.
    """
    pts, face = trimesh.sample.sample_surface(mesh, 4 * n, seed=int(rng.integers(2**31)))
    inward = -mesh.face_normals[face]
    origins = pts + 1e-4 * inward
    locs, ray_idx, _ = mesh.ray.intersects_location(origins, inward, multiple_hits=False)
    order = np.argsort(ray_idx, kind="stable")
    locs, ray_idx = locs[order], ray_idx[order]
    width = np.linalg.norm(locs - pts[ray_idx], axis=1)
    keep = (width > 0.005) & (width <= max_width_m)
    locs, ray_idx, width = locs[keep][:n], ray_idx[keep][:n], width[keep][:n]
    x = (locs - pts[ray_idx]) / width[:, None]
    ref = rng.normal(size=(len(x), 3))
    z = ref - (ref * x).sum(1, keepdims=True) * x
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    y = np.cross(z, x)
    T = np.eye(4)[None].repeat(len(x), axis=0)
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2] = x, y, z
    T[:, :3, 3] = 0.5 * (locs + pts[ray_idx])
    return T, width


@dataclass
class BenchScene:
    scene: SettledScene
    grasps: dict[int, tuple[np.ndarray, np.ndarray]]  # instance -> (T_world_tcp (n,4,4), width (n,))
    category: str
    drop_cpu_s: float


def _supports_sampler(unit: ProceduralUnit, margin: float = 0.04):
    sups = unit.supports
    areas = np.array([s.area for s in sups])

    def sample(rng: np.random.Generator):
        i = int(rng.choice(len(sups), p=areas / areas.sum()))
        s = sups[i]
        x = rng.uniform(s.xmin + margin, s.xmax - margin)
        y = rng.uniform(s.ymin + margin, s.ymax - margin)
        return i, np.array([x, y, s.height])

    def contains(i: int, xy: np.ndarray) -> np.ndarray:
        s = sups[i]
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        return (xy[:, 0] >= s.xmin) & (xy[:, 0] <= s.xmax) & (xy[:, 1] >= s.ymin) & (xy[:, 1] <= s.ymax)

    return sample, contains, float(areas.sum())


def build_scene(tmp: Path, index: int, category: str, n_objects: int, grasps_per_object: int,
                rng: np.random.Generator, max_width_m: float = 0.1) -> BenchScene:
    """Drop ``n_objects`` (expected) built-in objects on a procedural table/shelf and sample grasps."""
    import time

    unit = generate_unit(category, rng)
    furniture = furniture_from_boxes(tmp / f"scene{index}", f"{category}{index}", unit.box_sizes, unit.box_centers)
    names = generator_names("procedural-household", 18) + generator_names("blocks", 12)
    cands, meshes = [], {}
    for name in names:
        gen = "blocks" if name in generator_names("blocks", 12) else "procedural-household"
        c, m = object_candidate(tmp / "objects", gen, name)
        cands.append(c)
        meshes[c.object_id] = m
    sample, contains, _ = _supports_sampler(unit)
    cfg = DropConfig()
    t0 = time.process_time()
    with DropWorld(furniture, cfg) as dw:
        result = drop_objects(dw, f"bench-{index}", furniture, float(n_objects), cands, sample, contains, cfg, rng)
    drop_cpu = time.process_time() - t0
    grasps = {}
    for obj in result.scene.objects:
        mesh = meshes[obj.object_id].copy()
        mesh.apply_scale(obj.scale)
        T_obj_tcp, width = antipodal_grasps(mesh, grasps_per_object, max_width_m, rng)
        grasps[obj.instance] = (obj.T_world_obj @ T_obj_tcp, width)
    return BenchScene(scene=result.scene, grasps=grasps, category=category, drop_cpu_s=drop_cpu)
