"""Stage ``objects.prepare`` (SPEC §2 steps 1-6): one unit per object of the configured sets.

Per object: load (mesh file, URDF-referenced meshes, or a built-in generator), apply the
set's scale rule, clean and validate, find convex hulls (built-in parts, source pieces,
a single hull for convex meshes, or cached CoACD), compute mass properties from the
mesh, **recentre so the object frame origin is the centre of mass** (the axes stay
those of the source; pybullet's principal-axes inertial frame is converted away by
``stages.physics``, see ``schemas.conventions``), then stable poses and the
EGAD shape complexity. Writes record.json, object.urdf, visual.obj, collision.obj
(one ``o`` per hull) and hulls.npz into the unit directory.
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import trimesh

from homegrasp.object_sets import ObjectEntry, resolve_sets
from homegrasp.pipeline.io.meshes import files_sha256, read_obj_pieces, read_urdf_meshes, write_obj
from homegrasp.pipeline.io.objects import read_source_mass, write_hulls, write_object, write_object_urdf
from homegrasp.pipeline.stage import Stage, UnitContext, UnitRejected
from homegrasp.schemas.config import config_from_json
from homegrasp.schemas.config.objects import COACD_PROFILES
from homegrasp.schemas.objects import HullDeviation, ObjectRecord, StablePose
from homegrasp.stages.sim.gripper_model import load_gripper

from .convex_decomposition import decompose, is_convex, mesh_hash, pieces_if_convex, tighten_hulls
from .hull_deviation import hull_deviation
from .mesh_cleaning import apply_scale, clean_mesh, load_mesh_file, solid_wall, validate_extent
from .object_metrics import angular_deficit_entropy, complexity_value, stable_poses
from .procedural_objects import id_rng, make_builtin

__all__ = ["STAGE", "entries_by_id", "prepare_object", "mass_properties", "bounded_hulls", "object_mass"]


@functools.lru_cache(maxsize=8)
def _entries(config_json: str) -> dict[str, ObjectEntry]:
    return {e.id: e for e in resolve_sets(config_from_json(config_json))}


def entries_by_id(config) -> dict[str, ObjectEntry]:
    """All object entries of ``config`` by id (cached per config)."""
    return _entries(config.to_json())


def list_units(config) -> list[str]:
    return [e.id for e in resolve_sets(config)]


def _scale_factor(entry: ObjectEntry, mesh: trimesh.Trimesh, max_opening_m: float) -> float:
    rule = entry.manifest.scale
    if rule.rule == "keep":
        return 1.0
    if rule.rule == "factor":
        return float(rule.factors.get(entry.name, rule.factor))
    if rule.rule == "revert_normalisation":
        if entry.name not in rule.factors:
            raise UnitRejected(f"scale: no normalisation factor for {entry.name!r} in the set's factor table")
        return float(rule.factors[entry.name])
    width = float(np.min(mesh.bounding_box_oriented.primitive.extents))
    if width <= 0:
        raise UnitRejected("zero volume: oriented bounding box has zero width")
    if rule.rule == "egad":
        return rule.egad_width_fraction * max_opening_m / width
    lo, hi = rule.width_range_m  # random_width: the object's own generator, not the run's
    return float(id_rng(entry.id + "/scale").uniform(lo, hi)) / width


def object_mass(entry: ObjectEntry, volume_m3: float, default_density: float) -> tuple[float, str]:
    """(mass kg, how it came about) by the set's mass rule (``schemas.objects.MassRule``).
    Draws (range, jitter) come from the object's own generator ``id_rng(id + "/mass")``,
    range first. Raises UnitRejected (``mass: …``) where rule ``source`` finds no mass."""
    rule = entry.manifest.mass
    rng = id_rng(entry.id + "/mass")
    density = rule.density or default_density
    if rule.rule == "table" and entry.name in rule.table:
        mass, origin = float(rule.table[entry.name]), f"table {float(rule.table[entry.name]):.6g} kg"
    elif rule.rule == "range":
        mass = float(rng.uniform(*rule.range_kg))
        origin = f"range U({rule.range_kg[0]:g}, {rule.range_kg[1]:g}) kg drew {mass:.6g} kg"
    elif rule.rule == "source":
        where = entry.path if entry.path is not None and entry.path.suffix.lower() in (".urdf", ".sdf") else None
        try:
            stated = read_source_mass(where) if where is not None else None
        except (OSError, ValueError, ET.ParseError) as exc:
            raise UnitRejected(f"mass: rule 'source' cannot read a mass from {where.name}: {exc}") from None
        if stated is None:
            what = f"{where.name} states no <inertial><mass>" if where is not None else \
                f"the source {entry.source!r} is not a URDF or SDF"
            raise UnitRejected(f"mass: rule 'source' needs a mass in the source file; {what}")
        mass, origin = stated, f"source {where.name} {stated:.6g} kg"
    else:
        mass = density * volume_m3
        origin = (f"{'table has no entry, ' if rule.rule == 'table' else ''}density {density:g} kg/m^3 x "
                  f"volume {volume_m3:.6g} m^3")
    if rule.jitter is not None:
        factor = float(rng.uniform(*rule.jitter))
        mass *= factor
        origin += f", x jitter U({rule.jitter[0]:g}, {rule.jitter[1]:g}) drew {factor:.6g}"
    return mass, origin


def mass_properties(mesh: trimesh.Trimesh, hulls: list[np.ndarray]) -> tuple[float, np.ndarray, np.ndarray, str]:
    """(volume m³, COM (3,) m, inertia per unit density (3, 3) m⁵ about the COM, source).

    From the mesh when it is watertight; otherwise from the union of the hulls (volume
    integrals add up over bodies; overlaps between hulls count twice, a small error)."""
    body = mesh if mesh.is_watertight and mesh.volume > 0 else trimesh.util.concatenate(
        [trimesh.convex.convex_hull(h) for h in hulls])
    source = "mesh" if body is mesh else "hulls"
    props = trimesh.Trimesh(body.vertices, body.faces, process=False)
    props.density = 1.0
    volume = float(props.volume)
    if volume <= 0:
        raise UnitRejected("zero volume: enclosed volume is not positive")
    return volume, np.asarray(props.center_mass, dtype=np.float64), np.asarray(props.moment_inertia), source


def _within_bound(d: HullDeviation, cfg) -> bool:
    return d.p99_m <= cfg.hull_p99_bound_m and d.max_m <= cfg.hull_max_bound_m


def bounded_hulls(object_id: str, mesh: trimesh.Trimesh, hulls: list[np.ndarray], decomposition: str, cfg,
                  cache_dir: Path, count, notes: list[str]) -> tuple[list[np.ndarray], str, HullDeviation]:
    """Hulls whose union stays within the hull bound of ``mesh`` (the object's solid, m).

    Measures ``hulls`` (``hull_deviation``, the object's own generator); while the bound
    fails, tries in turn: the hulls cut back to the solid (``tighten_hulls``, where
    ``hull_tighten``), then CoACD at ``coacd_profile`` (when the hulls were not CoACD's:
    source pieces, a single hull) and each of ``coacd_refine`` (cached), each followed by
    its tightened hulls. Where the last candidate's p99 stands above the bound by more than
    ``hull_skip_factor`` times, the next rung is skipped (one at a time, never the last: one
    rung does not close so wide a gap -- pybullet's V-HACD mug at p99 20.9 mm goes past
    ``fast``, 5.95 mm, to ``fine``). An empty ``coacd_refine`` only measures.
    The first candidate within the bound wins, else the one with the smallest max deviation,
    with a ``hull deviation`` note -- or UnitRejected where the config sets
    ``max_hull_deviation_m`` and it is exceeded. Returns (hulls, decomposition, deviation)."""
    def measure(h: list[np.ndarray]) -> HullDeviation:
        return hull_deviation(mesh.vertices, mesh.faces, h, id_rng(object_id + "/hull_deviation"))

    tried = [(hulls, decomposition, measure(hulls), False)]
    if decomposition == "procedural_parts" or _within_bound(tried[0][2], cfg):
        return tried[0][:3]
    if not mesh.is_watertight and cfg.coacd_refine:  # source pieces of an open visual mesh: CoACD cuts its wall
        try:
            mesh, wall_note = solid_wall(mesh, cfg.surface_wall_thickness_m)
        except UnitRejected:
            pass
        else:
            notes.append(wall_note.replace("(rendered mesh unchanged)", "for the hulls (rendered mesh unchanged)"))
            tried = [(hulls, decomposition, measure(hulls), False)]

    def tightened(h: list[np.ndarray], kind: str) -> bool:
        """Append ``h`` cut back to the solid; True if that is within the bound."""
        t = tighten_hulls(mesh, h) if cfg.hull_tighten and kind != "single_hull" else []
        if t:
            tried.append((t, kind, measure(t), True))
        return bool(t) and _within_bound(tried[-1][2], cfg)

    if mesh.is_watertight and cfg.coacd_refine and not tightened(hulls, decomposition):  # CoACD needs a solid
        first = (cfg.coacd_profile,) if decomposition != "coacd" else ()
        ladder = first + tuple(p for p in cfg.coacd_refine if p != cfg.coacd_profile)
        skipped = False
        for i, profile in enumerate(ladder):
            far = tried[-1][2].p99_m > cfg.hull_skip_factor * cfg.hull_p99_bound_m
            if far and not skipped and i < len(ladder) - 1:
                skipped = True
                continue
            skipped = False
            h = decompose(mesh, COACD_PROFILES[profile], cache_dir, count)
            if not h:
                continue
            tried.append((h, "coacd", measure(h), False))
            if _within_bound(tried[-1][2], cfg) or tightened(h, "coacd"):
                break
    best = tried[-1] if _within_bound(tried[-1][2], cfg) else min(tried, key=lambda t: t[2].max_m)
    if best is not tried[0]:
        d0 = tried[0][2]
        n_coacd = sum(t[1] == "coacd" and not t[3] for t in tried[1:])
        notes.append(f"hulls refined: {tried[0][1]} ({d0.n_hulls} hulls) stood out by p99 {1000 * d0.p99_m:.2f} mm / "
                     f"max {1000 * d0.max_m:.2f} mm; {n_coacd} CoACD decomposition(s) tried")
    if best[3]:
        notes.append(f"hulls tightened: each hull cut back to the solid it covers, conv(mesh ∩ hull) "
                     f"({best[2].n_hulls} hulls, p99 {1000 * best[2].p99_m:.2f} mm / max {1000 * best[2].max_m:.2f} mm)")
    d = best[2]
    if not _within_bound(d, cfg):
        text = (f"hull deviation: p99 {1000 * d.p99_m:.2f} mm, max {1000 * d.max_m:.2f} mm above the bound "
                f"({1000 * cfg.hull_p99_bound_m:g} / {1000 * cfg.hull_max_bound_m:g} mm) after {len(tried)} candidate(s)")
        if cfg.max_hull_deviation_m is not None and d.max_m > cfg.max_hull_deviation_m:
            raise UnitRejected(f"{text}; objects.max_hull_deviation_m is {1000 * cfg.max_hull_deviation_m:g} mm")
        notes.append(text)
    return best[:3]


def _collision_hulls(path: Path, scale: np.ndarray, T: np.ndarray, visual_path: Path, cfg, cache_dir: Path,
                     count, notes: list[str]) -> list[np.ndarray] | None:
    """Hulls from a source collision mesh (scaled by ``scale`` then moved by ``T``): its ``o``
    blocks if all are convex (V-HACD output), else its connected components -- convex ones
    kept, concave ones decomposed with CoACD (cached).
    None if the file is the visual mesh itself and has no convex blocks (one body)."""
    raw = read_obj_pieces(path)
    if raw is not None:
        pieces = pieces_if_convex([(p * scale) @ T[:3, :3].T + T[:3, 3] for p in raw])
        if pieces is not None:
            return pieces
    if path == visual_path:
        return None
    mesh = apply_scale(load_mesh_file(path), scale, T)
    mesh.merge_vertices(merge_tex=True, merge_norm=True)
    hulls: list[np.ndarray] = []
    for comp in mesh.split(only_watertight=False):
        if len(comp.vertices) < 4:
            continue
        convex = pieces_if_convex([np.asarray(comp.vertices)])
        if convex is not None:
            hulls.extend(convex)
        else:  # CoACD's own preprocessing also copes with open components
            hulls.extend(decompose(comp, COACD_PROFILES[cfg.coacd_profile], cache_dir, count))
            notes.append("concave collision component decomposed with CoACD")
    return hulls or None


def _load(entry: ObjectEntry, cfg, cache_dir: Path, count, notes: list[str]
          ) -> tuple[trimesh.Trimesh, list[np.ndarray] | None, str, str, bool]:
    """(mesh, hulls or None, decomposition kind, source sha256, is_clean)."""
    if entry.kind == "builtin":
        src = entry.manifest.source
        mesh, parts = make_builtin(src.generator, entry.name, entry.id)
        return mesh, parts, "procedural_parts", mesh_hash(mesh.vertices, mesh.faces), True
    assert entry.path is not None
    if entry.kind == "urdf":
        visual, collision = read_urdf_meshes(entry.path)
        vref = visual or collision
        mesh = apply_scale(load_mesh_file(vref.path), vref.scale, vref.T_link_geom)
        cref = collision or visual
        files = [entry.path, vref.path] + ([cref.path] if cref.path != vref.path else [])
        hulls = _collision_hulls(cref.path, cref.scale, cref.T_link_geom, vref.path, cfg, cache_dir, count, notes)
        return mesh, hulls, "source_pieces", files_sha256(files), False
    mesh = load_mesh_file(entry.path)
    raw = read_obj_pieces(entry.path)
    pieces = pieces_if_convex(raw) if raw is not None else None
    return mesh, pieces, "source_pieces", files_sha256([entry.path]), False


def prepare_object(entry: ObjectEntry, config, cache_dir: Path, count=None) -> tuple[ObjectRecord, dict]:
    """Prepare one object. Returns (record, files) where files maps the record's file names
    to their content: ``visual`` (V, F), ``collision`` [(V, F), ...], ``hulls`` [(k, 3), ...].
    Raises UnitRejected with a specific reason for bad input."""
    if entry.problem:
        raise UnitRejected(entry.problem)
    cfg = config.objects
    notes: list[str] = []
    mesh, hulls, decomposition, sha, is_clean = _load(entry, cfg, cache_dir, count, notes)
    if not np.isfinite(np.asarray(mesh.vertices)).all():
        raise UnitRejected("non-finite vertices: NaN/inf coordinates")
    s = _scale_factor(entry, mesh, load_gripper(config.gripper, cache_dir).max_opening_m)
    if s != 1.0:
        mesh = apply_scale(mesh, s)
        hulls = [h * s for h in hulls] if hulls is not None else None
    if not is_clean:
        mesh, clean_notes = clean_mesh(mesh, require_watertight=hulls is None,
                                       max_voxel_volume_change=cfg.repair_max_volume_change, allow_open=hulls is None)
        notes += clean_notes
    validate_extent(mesh, cfg.min_extent_m, cfg.max_extent_m)
    solid = mesh  # the physics solid: the visual mesh, or a wall grown from its open surface
    if hulls is None and not mesh.is_watertight:
        solid, wall_note = solid_wall(mesh, cfg.surface_wall_thickness_m)
        notes.append(wall_note)
    if hulls is None:
        if is_convex(solid, cfg.convex_volume_ratio):
            hulls, decomposition = [np.asarray(solid.convex_hull.vertices, dtype=np.float64)], "single_hull"
        else:
            hulls, decomposition = decompose(solid, COACD_PROFILES[cfg.coacd_profile], cache_dir, count), "coacd"
            if not hulls:
                raise UnitRejected("convex decomposition returned no hulls")
    hulls, decomposition, deviation = bounded_hulls(entry.id, solid, hulls, decomposition, cfg, cache_dir, count, notes)

    volume, com, inertia_unit, mass_source = mass_properties(solid, hulls)
    if mass_source == "hulls":
        notes.append("mass properties from hulls (visual mesh not watertight)")
    mass, mass_origin = object_mass(entry, volume, cfg.default_density)
    inertia = inertia_unit * (mass / volume)

    # recentre: the object frame origin IS the centre of mass
    mesh = trimesh.Trimesh(np.asarray(mesh.vertices) - com, mesh.faces, process=False)
    hulls = [np.asarray(h, dtype=np.float64) - com for h in hulls]
    all_hull_pts = np.concatenate(hulls)
    T_poses, probs = stable_poses(all_hull_pts, cfg.max_stable_poses, cfg.min_stable_pose_probability)
    entropy = angular_deficit_entropy(mesh.vertices, mesh.faces, cfg.complexity_edge_fraction)
    hull_meshes = [trimesh.convex.convex_hull(h) for h in hulls]
    lo, hi = mesh.bounds
    record = ObjectRecord(
        id=entry.id, name=entry.name, set=entry.set_name, source=entry.source, source_sha256=sha,
        category=entry.category(), split=entry.split(), scale=s, mass_kg=mass, com_source=com.tolist(),
        inertia=inertia.tolist(), bbox_min=lo.tolist(), bbox_max=hi.tolist(), extents_m=(hi - lo).tolist(),
        volume_m3=volume, area_m2=float(mesh.area), watertight=bool(mesh.is_watertight),
        n_vertices=len(mesh.vertices), n_faces=len(mesh.faces), n_hulls=len(hulls), decomposition=decomposition,
        stable_poses=[StablePose(T_plane_obj=T.tolist(), probability=float(p)) for T, p in zip(T_poses, probs)],
        complexity_entropy=entropy, complexity=complexity_value(entropy, cfg.complexity_bits_per_level),
        difficulty=None, lateral_friction=cfg.lateral_friction, rolling_friction=cfg.rolling_friction,
        spinning_friction=cfg.spinning_friction, notes=notes, mass_origin=mass_origin, hull_deviation=deviation)
    files = {"visual": (mesh.vertices, mesh.faces),
             "collision": [(m.vertices, m.faces) for m in hull_meshes],
             "hulls": [np.asarray(m.vertices, dtype=np.float64) for m in hull_meshes]}
    return record, files


def write_prepared(out_dir: Path, record: ObjectRecord, files: dict) -> None:
    """Write the unit's files (names from ``record.files``)."""
    out_dir = Path(out_dir)
    header = "homegrasp prepared mesh (object frame, metres)"
    write_obj(out_dir / record.files.visual, [files["visual"]], names=["visual"], header=header)
    write_obj(out_dir / record.files.collision, files["collision"], names=[f"hull_{i:03d}" for i in range(len(files["collision"]))],
              header=header)
    write_hulls(out_dir / record.files.hulls, files["hulls"])
    write_object_urdf(out_dir / record.files.urdf, record.id, record.mass_kg, np.asarray(record.inertia),
               record.files.visual, record.files.collision, record.lateral_friction, record.rolling_friction,
               record.spinning_friction)
    write_object(out_dir, record)


def run_unit(ctx: UnitContext) -> None:
    entries = entries_by_id(ctx.config)
    if ctx.key not in entries:
        raise UnitRejected(f"unknown object id {ctx.key!r} for the configured sets")
    record, files = prepare_object(entries[ctx.key], ctx.config, ctx.cache_dir, ctx.count)
    write_prepared(ctx.out_dir, record, files)
    ctx.count("objects_prepared", 1)
    ctx.count(f"decomposition_{record.decomposition}", 1)


def unit_salts(config) -> dict[str, str]:
    """Each object's own rules (its set manifest and source), so editing one manifest
    re-prepares that set's objects only."""
    return {e.id: f"{e.source}|{e.kind}|{e.problem}|{e.manifest.model_dump_json()}" for e in resolve_sets(config)}


STAGE = Stage(
    name="objects.prepare",
    inputs=(),
    # Which sets and how many objects decide which units exist, not what a unit holds.
    config_sections=("objects", "!objects.sets", "!objects.max_per_set", "!objects.select", "gripper"),
    version="2",
    list_units=list_units,
    run_unit=run_unit,
    unit_salts=unit_salts,
    description="Load, clean, scale, decompose (cached CoACD), mass/inertia, stable poses, complexity; one unit per object.",
)
