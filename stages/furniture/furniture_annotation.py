"""Stage ``furniture.annotate``: one unit per furniture unit (SPEC §3, thesis §5.2.2).

Units: procedural ``table-000``… and ``shelf-000``… (config.furniture.n_tables /
n_shelves), generated from the unit's generator, plus ``ext-<id>`` units from the
manifests in config.furniture.manifests (user meshes or Gazebo SDF models).

Every unit is annotated from its mesh alone (``stages.workspaces``,
``stages.camera_regions``) and written as ``annotation.json``, ``furniture.urdf``
(static, mass 0) and ``visual.obj`` (plus ``collision.obj`` for external meshes,
used as a static concave triangle mesh in pybullet: static furniture never needs
a convex decomposition).

Splits (70/15/15, ``config.furniture.split_fractions``): within each procedural
category the n units get ``largest-remainder`` counts (train first on ties, at
least one train unit whenever n >= 1), assigned by index: the first units are
train, then val, then test. Units are independent draws, so index order is as good
as a shuffle and the assignment is reproducible from the config alone. External
units take the manifest's split, else a hash of their id (sha256 -> [0, 1)).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from homegrasp.pipeline.io import furniture as fio
from homegrasp.pipeline.io.furniture import FURNITURE_OBJ_FORMAT
from homegrasp.pipeline.io.meshes import files_sha256, read_obj, write_obj
from homegrasp.pipeline.stage import Stage, UnitContext, UnitRejected
from homegrasp.schemas.config import HomegraspConfig
from homegrasp.schemas.config.furniture import FurnitureConfig
from homegrasp.schemas.conventions import make_transform, quat_to_matrix
from homegrasp.schemas.furniture import (
    AnnotationFiles,
    BoxSpec,
    FurnitureAnnotation,
    FurnitureManifest,
    MeshSource,
    ProceduralSource,
    Workspace,
    stored_ring,
)
from homegrasp.schemas.tolerances import ANNOTATION_ROUNDING
from homegrasp.stages.furniture import camera_regions as cr
from homegrasp.stages.furniture import procedural_furniture as pf
from homegrasp.stages.furniture.workspaces import extract_workspaces, horizontal_regions
from homegrasp.stages.sim.scene_model import FurnitureModel

STAGE_NAME = "furniture.annotate"
PREFIX = {"table": "table", "shelf": "shelf"}
DIGITS = 6  # coordinates are rounded to micrometres: stable JSON, far below any tolerance


def _r(x: float) -> float:
    return round(float(x), DIGITS)


# ---------------------------------------------------------------- splits and keys


def split_counts(n: int, fractions: tuple[float, float, float]) -> tuple[int, int, int]:
    """Largest-remainder split of n units (train first on ties; train >= 1 when n >= 1)."""
    f = np.asarray(fractions, dtype=np.float64) / np.sum(fractions)
    raw = f * n
    counts = np.floor(raw).astype(int)
    order = sorted(range(3), key=lambda i: (-(raw[i] - counts[i]), i))
    for i in order[: n - counts.sum()]:
        counts[i] += 1
    if n >= 1 and counts[0] == 0:
        j = int(np.argmax(counts))
        counts[j] -= 1
        counts[0] += 1
    return int(counts[0]), int(counts[1]), int(counts[2])


def split_of_index(index: int, n: int, fractions: tuple[float, float, float]) -> str:
    tr, va, _ = split_counts(n, fractions)
    return "train" if index < tr else "val" if index < tr + va else "test"


def split_of_id(unit_id: str, fractions: tuple[float, float, float]) -> str:
    u = int.from_bytes(hashlib.sha256(unit_id.encode()).digest()[:8], "little") / 2**64
    c = np.cumsum(np.asarray(fractions) / np.sum(fractions))
    return "train" if u < c[0] else "val" if u < c[1] else "test"


def external_units(cfg: FurnitureConfig) -> list[tuple[FurnitureManifest, Path]]:
    """(manifest entry, source path) of every user unit of the configured manifests."""
    return [(m, p) for m, p, _ in external_units_with_dirs(cfg)]


def external_units_with_dirs(cfg: FurnitureConfig) -> list[tuple[FurnitureManifest, Path, Path]]:
    """(manifest entry, source path, the manifest file's folder) of every user unit."""
    out = []
    for manifest in cfg.manifests:
        out.extend((m, p, Path(manifest).parent) for m, p in fio.read_manifest_file(Path(manifest)))
    return out


# Version of the external-unit reader: part of each ext unit's fingerprint, so roots
# annotated by an older reader (SDF collision = visual, no COLLADA units) re-annotate
# their user units only; procedural units keep theirs.
EXTERNAL_READER_VERSION = "2"


def unit_salts(config: HomegraspConfig) -> dict[str, str]:
    """Per external unit: the reader version and its manifest entry (editing one entry
    re-annotates that unit only). Procedural units have no salt."""
    return {f"ext-{m.id}": f"reader {EXTERNAL_READER_VERSION}|{m.model_dump_json()}"
            for m, _ in external_units(config.furniture)}


def list_units(config: HomegraspConfig) -> list[str]:
    cfg = config.furniture
    keys = [f"table-{i:03d}" for i in range(cfg.n_tables)] + [f"shelf-{i:03d}" for i in range(cfg.n_shelves)]
    keys += [f"ext-{m.id}" for m, _ in external_units(cfg)]
    return keys


# ---------------------------------------------------------------- geometry -> annotation


def boxes_to_specs(sizes: np.ndarray, centers: np.ndarray) -> tuple[BoxSpec, ...]:
    return tuple(BoxSpec(size=tuple(_r(v) for v in s), position=tuple(_r(v) for v in c))
                 for s, c in zip(sizes, centers))


def wall_boxes(vertices: np.ndarray, sides: tuple[tuple[str, float], ...], cfg: FurnitureConfig) -> tuple[BoxSpec, ...]:
    """Walls against sides ('back' = +y, 'front' = -y, 'left' = -x, 'right' = +x) of the bounding box.

    Each wall is ``wall_thickness_m`` thick, ``wall_height_m`` tall and long enough to
    span the whole camera band along that side.
    """
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    t, h = cfg.wall_thickness_m, cfg.wall_height_m
    reach = 2 * (cfg.camera_band_max_m + cfg.wall_clearance_m)
    cx, cy = (lo[:2] + hi[:2]) / 2
    out = []
    for side, gap in sides:
        if side in ("back", "front"):
            length = hi[0] - lo[0] + reach
            y = hi[1] + gap + t / 2 if side == "back" else lo[1] - gap - t / 2
            out.append(BoxSpec(size=(_r(length), _r(t), _r(h)), position=(_r(cx), _r(y), _r(h / 2))))
        else:
            length = hi[1] - lo[1] + reach
            x = hi[0] + gap + t / 2 if side == "right" else lo[0] - gap - t / 2
            out.append(BoxSpec(size=(_r(t), _r(length), _r(h)), position=(_r(x), _r(cy), _r(h / 2))))
    return tuple(out)


def box_arrays(boxes: tuple[BoxSpec, ...]) -> tuple[np.ndarray, np.ndarray]:
    """BoxSpecs -> ((B, 3) sizes, (B, 4, 4) T_world_box)."""
    if not boxes:
        return np.zeros((0, 3)), np.zeros((0, 4, 4))
    sizes = np.array([b.size for b in boxes], dtype=np.float64)
    R = quat_to_matrix(np.array([b.quat_wxyz for b in boxes], dtype=np.float64))
    T = make_transform(R, np.array([b.position for b in boxes], dtype=np.float64))
    return sizes, T


def check_size(vertices: np.ndarray, faces: np.ndarray, cfg: FurnitureConfig) -> None:
    """Reject empty or implausibly sized units (UnitRejected with the reason)."""
    if len(faces) == 0 or len(vertices) == 0:
        raise UnitRejected("empty mesh: no faces")
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    if hi[2] - lo[2] > cfg.max_height_m:
        raise UnitRejected(f"unit is {hi[2] - lo[2]:.2f} m tall, above max_height_m {cfg.max_height_m} "
                           "(wrong unit factor?)")
    extent = float(np.max(hi[:2] - lo[:2]))
    if extent > cfg.max_footprint_m:
        raise UnitRejected(f"unit footprint is {extent:.2f} m across, above max_footprint_m {cfg.max_footprint_m} "
                           "(wrong unit factor?)")


def annotate(unit_id: str, category: str, split: str, source, vertices: np.ndarray, faces: np.ndarray,
             collision_boxes: tuple[BoxSpec, ...], walls: tuple[BoxSpec, ...], cfg: FurnitureConfig,
             files: AnnotationFiles = AnnotationFiles()) -> FurnitureAnnotation:
    """Annotate a unit from its mesh ((V, 3) m, unit frame; (F, 3) int) and its wall boxes.

    Raises UnitRejected with a specific reason: empty/oversized mesh, no horizontal
    upward face, no usable workspace, empty camera-origin or look-to region.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    check_size(vertices, faces, cfg)
    kept, dropped = extract_workspaces(
        vertices, faces, normal_tolerance_rad=cfg.normal_tolerance_rad, min_area=cfg.min_workspace_area_m2,
        min_width=cfg.min_workspace_width_m, min_headroom=cfg.min_headroom_m, ray_spacing=cfg.headroom_ray_spacing_m,
        min_headroom_fraction=cfg.min_headroom_fraction, height_tol=cfg.height_merge_tol_m)
    if not kept and not dropped:
        raise UnitRejected(f"no horizontal upward face (normal within {cfg.normal_tolerance_rad} rad of +z)")
    if not kept:
        reasons = sorted({d.reason for d in dropped})
        raise UnitRejected(f"no usable workspace: {len(dropped)} horizontal regions dropped ({', '.join(reasons)})")
    workspaces = tuple(Workspace(polygon=stored_ring(r.polygon.exterior.coords),
                                 holes=tuple(stored_ring(h.coords) for h in r.polygon.interiors),
                                 height=_r(r.height), area=_r(r.area)) for r in kept)
    hull = cr.footprint_hull(vertices, faces, cfg.concave_hull_ratio)
    wall_sizes, T_walls = box_arrays(walls)
    origin_region = cr.camera_origin_region(hull, cr.wall_footprints(wall_sizes, T_walls), cfg.camera_band_min_m,
                                            cfg.camera_band_max_m, cfg.wall_clearance_m)
    camera_parts = cr.region_parts(origin_region)
    camera_cells = cr.rasterise(cr.region_geometry(camera_parts), cfg.raster_cell_m)
    if len(camera_cells) == 0:
        raise UnitRejected("camera-origin region is empty (walls on all sides or too close to the unit)")
    look_parts = cr.region_parts(cr.look_to_region(hull, cfg.look_to_dilation_m))
    look_cells = cr.rasterise(cr.region_geometry(look_parts), cfg.raster_cell_m)
    if len(look_cells) == 0:
        raise UnitRejected("look-to region is empty")
    heights = [w.height for w in workspaces]
    look_range = (_r(min(heights) - cfg.look_to_below_lowest_m), _r(max(heights) + cfg.look_to_above_highest_m))
    wa = sum(w.area for w in workspaces)
    lv = cr.region_area(look_parts) * (look_range[1] - look_range[0])  # true area, not whole cells (eq. 5.2)
    return FurnitureAnnotation(
        id=unit_id, category=category, split=split, source=source, height=_r(vertices[:, 2].max()),
        footprint=stored_ring(hull.exterior.coords), collision_boxes=collision_boxes, walls=walls, workspaces=workspaces,
        camera_region=camera_parts, look_to_region=look_parts,
        camera_cells=tuple(map(tuple, camera_cells.tolist())), look_to_cells=tuple(map(tuple, look_cells.tolist())),
        cell_size=cfg.raster_cell_m, camera_height_range=(cfg.camera_height_min_m, cfg.camera_height_max_m),
        look_to_height_range=look_range, wa=_r(wa), lv=_r(lv), lambda_o=_r(wa / cfg.area_per_object_m2),
        lambda_i=_r(lv / cfg.volume_per_image_m3), files=files)


def parse_key(key: str) -> tuple[str, int]:
    kind, _, idx = key.partition("-")
    if kind not in PREFIX or not idx.isdigit():
        raise UnitRejected(f"not a procedural furniture key: {key!r}")
    return kind, int(idx)


def build_procedural(key: str, cfg: FurnitureConfig, rng: np.random.Generator):
    """(annotation, mesh, unit) of procedural unit ``key`` drawn from ``rng``."""
    category, index = parse_key(key)
    n = cfg.n_tables if category == "table" else cfg.n_shelves
    unit = pf.generate_unit(category, rng)
    mesh = pf.boxes_mesh(unit.box_sizes, unit.box_centers)
    boxes = boxes_to_specs(unit.box_sizes, unit.box_centers)
    corners = np.vstack([unit.box_centers - unit.box_sizes / 2, unit.box_centers + unit.box_sizes / 2])
    walls = wall_boxes(corners, (("back", 0.0),), cfg) if unit.wall_behind else ()
    source = ProceduralSource(generator=unit.generator, params=unit.params)
    ann = annotate(key, category, split_of_index(index, n, cfg.split_fractions), source, mesh.vertices, mesh.faces,
                   boxes, walls, cfg)
    return ann, mesh, unit


def build_external_geometry(manifest: FurnitureManifest, mesh_path: Path, cfg: FurnitureConfig,
                            manifest_dir: Path | None = None):
    """(annotation, collision (V, 3), (F, 3), visual (V', 3), (F', 3)) of a user unit, centred on the floor.

    Workspaces and camera regions come from the collision geometry (what objects rest
    on); the visual geometry is what renders. Gazebo ``model://`` URIs search
    ``cfg.model_path``, GAZEBO_MODEL_PATH / GZ_SIM_RESOURCE_PATH and ``manifest_dir``
    (default: the source's folder) with its parents. Raises UnitRejected for bad input.
    """
    mesh_path = Path(mesh_path)
    search = fio.model_search_path(cfg.model_path, manifest_dir if manifest_dir is not None else mesh_path.parent)
    try:
        geo = fio.load_furniture_geometry(mesh_path, manifest.unit_factor, manifest.up_axis, search, manifest.model)
    except FileNotFoundError as exc:
        raise UnitRejected(str(exc)) from None
    except ImportError:  # a missing declared dependency is a broken install, not bad input
        raise
    except Exception as exc:  # a file trimesh cannot parse is bad input, not a transient error
        raise UnitRejected(f"cannot read furniture mesh {mesh_path.name}: {type(exc).__name__}: {exc}") from None
    if len(geo.collision_faces) == 0:
        raise UnitRejected("empty mesh: no faces" + (" (no collision geometry in the SDF)"
                                                     if mesh_path.suffix.lower() == ".sdf" else ""))
    lo, hi = geo.collision_vertices.min(axis=0), geo.collision_vertices.max(axis=0)
    shift = np.array([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
    vertices = np.round(geo.collision_vertices + shift, 9)
    faces = geo.collision_faces
    separate = geo.visual_vertices is not geo.collision_vertices and not (
        geo.visual_vertices.shape == geo.collision_vertices.shape and np.array_equal(geo.visual_vertices, geo.collision_vertices)
        and np.array_equal(geo.visual_faces, geo.collision_faces))
    vis_v = np.round(geo.visual_vertices + shift, 9) if separate else vertices
    vis_f = geo.visual_faces if separate else faces
    walls = wall_boxes(vertices, tuple((w.side, w.gap_m) for w in manifest.walls), cfg)
    source = MeshSource(path=manifest.path, sha256=files_sha256([mesh_path]), unit_factor=geo.unit_factor,
                        up_axis=geo.up_axis, notes=tuple(geo.notes))
    split = manifest.split or split_of_id(manifest.id, cfg.split_fractions)
    files = AnnotationFiles(collision_mesh="collision.obj" if separate else "visual.obj")
    ann = annotate(f"ext-{manifest.id}", manifest.category, split, source, vertices, faces, (), walls, cfg, files)
    return ann, vertices, faces, vis_v, vis_f


def build_external(manifest: FurnitureManifest, mesh_path: Path, cfg: FurnitureConfig, manifest_dir: Path | None = None):
    """(annotation, collision vertices (V, 3), faces (F, 3)) of a user unit (see build_external_geometry)."""
    return build_external_geometry(manifest, mesh_path, cfg, manifest_dir)[:3]


def run_unit(ctx: UnitContext) -> None:
    cfg = ctx.config.furniture
    out = Path(ctx.out_dir)
    if ctx.key.startswith("ext-"):
        wanted = ctx.key[4:]
        match = [u for u in external_units_with_dirs(cfg) if u[0].id == wanted]
        if not match:
            raise UnitRejected(f"no manifest entry with id {wanted!r}")
        manifest, mesh_path, manifest_dir = match[0]
        ann, vertices, faces, vis_v, vis_f = build_external_geometry(manifest, mesh_path, cfg, manifest_dir)
        write_obj(out / ann.files.visual, [(vis_v, vis_f)], float_format=FURNITURE_OBJ_FORMAT)
        if ann.files.collision_mesh != ann.files.visual:
            write_obj(out / ann.files.collision_mesh, [(vertices, faces)], float_format=FURNITURE_OBJ_FORMAT)
        fio.write_furniture_urdf(out / ann.files.urdf, ann.id, ann.files.visual, (), ann.walls, ann.files.collision_mesh)
        ctx.count("external_units")
    else:
        ann, mesh, _ = build_procedural(ctx.key, cfg, ctx.rng)
        write_obj(out / ann.files.visual, [(mesh.vertices, mesh.faces)], float_format=FURNITURE_OBJ_FORMAT)
        fio.write_furniture_urdf(out / ann.files.urdf, ann.id, ann.files.visual, ann.collision_boxes, ann.walls)
        ctx.count("procedural_units")
    ctx.count("workspaces", len(ann.workspaces))
    fio.write_annotation(out / fio.ANNOTATION_FILE, ann)


def check_unit(unit_dir: Path, data: dict | None = None, ctx=None) -> list[tuple[str, object, str]]:
    """Violations of a committed unit: files present, regions non-empty, ranges consistent."""
    problems: list[tuple[str, object, str]] = []
    try:
        ann = fio.read_annotation(unit_dir)
    except Exception as exc:  # any parse/validation error is a violation to report, not a crash
        return [(fio.ANNOTATION_FILE, None, f"unreadable annotation: {exc}")]
    for name in (ann.files.urdf, ann.files.visual):
        if not (Path(unit_dir) / name).is_file():
            problems.append((name, None, "missing file"))
    if not ann.workspaces:
        problems.append((fio.ANNOTATION_FILE, "workspaces", "no workspace"))
    if not ann.camera_cells or not ann.look_to_cells:
        problems.append((fio.ANNOTATION_FILE, "cells", "empty camera-origin or look-to raster"))
    for i, w in enumerate(ann.workspaces):
        if not (ann.look_to_height_range[0] < w.height < ann.look_to_height_range[1]):
            problems.append((fio.ANNOTATION_FILE, i, "workspace height outside the look-to height range"))
    if abs(ann.wa - sum(w.area for w in ann.workspaces)) > ANNOTATION_ROUNDING:
        problems.append((fio.ANNOTATION_FILE, "wa", "wa differs from the sum of workspace areas"))
    if ann.version >= 2 and not (ann.camera_region and ann.look_to_region):
        problems.append((fio.ANNOTATION_FILE, "regions", "no camera-origin or look-to region polygon"))
    lv = cr.region_area(ann.look_to_region) * (ann.look_to_height_range[1] - ann.look_to_height_range[0])
    if ann.version >= 2 and abs(ann.lv - lv) > ANNOTATION_ROUNDING:
        problems.append((fio.ANNOTATION_FILE, "lv", "lv differs from the look-to region's area times its height range"))
    return problems


# ---------------------------------------------------------------- for the scene stage


def furniture_model(ann: FurnitureAnnotation, unit_dir: Path) -> FurnitureModel:
    """The scene-side model of an annotated unit: collision boxes + walls (mask), mesh for external units."""
    unit_dir = Path(unit_dir)
    boxes = tuple(ann.collision_boxes) + tuple(ann.walls)
    sizes, T = box_arrays(boxes)
    mask = np.array([False] * len(ann.collision_boxes) + [True] * len(ann.walls), dtype=bool)
    verts = faces = None
    if ann.files.collision_mesh:
        verts, faces = read_obj(unit_dir / ann.files.collision_mesh)
    return FurnitureModel(furniture_id=ann.id, urdf_path=unit_dir / ann.files.urdf, box_sizes=sizes, T_world_box=T,
                          mesh_vertices=verts, mesh_faces=faces, wall_box_mask=mask)


STAGE = Stage(
    name=STAGE_NAME,
    inputs=(),
    # model_path only says where to look for model:// files: the files' content (sha256,
    # mesh data) is what the output depends on.
    config_sections=("furniture", "!furniture.model_path"),
    version="2",  # 2: true camera-origin and look-to regions, lv from the true area
    list_units=list_units,
    run_unit=run_unit,
    unit_salts=unit_salts,
    checks=(check_unit,),
    description="Procedural and user furniture: workspaces, camera regions, URDF + mesh (SPEC §3).",
)

__all__ = ["STAGE", "annotate", "build_procedural", "build_external", "build_external_geometry", "furniture_model", "horizontal_regions",
           "split_counts", "list_units"]
