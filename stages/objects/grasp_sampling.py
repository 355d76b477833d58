"""Antipodal grasp sampling with robust force closure (SPEC §2) and stage ``objects.grasps``.

Per batch of contact points (all numpy, one batched ray cast per step):
1. contact 1: a surface point drawn uniformly by area, outward normal n1;
2. k = ``axes_per_contact`` closing axes a drawn uniformly inside the friction cone of
   half-angle atan(μ_s) (μ_s = ``sampling_friction``) around the inward normal −n1;
3. contact 2: the first surface the ray p1 + ε·a, direction a, leaves the object through
   (a back face, outward normal n2); the candidate is antipodal if a lies in the cone at
   contact 2 too (a · n2 ≥ cos atan μ_s) and the width |p2 − p1| ≤ the maximum opening;
4. ε_FC of every antipodal candidate (``force_closure.robust_force_closure``);
5. the best candidate per contact point is kept (also when its ε_FC is low: the
   distribution gives the grasp difficulty; scenes and labels threshold it).
Sampling stops at ``target_count`` grasps or after ``max_attempts`` contact points.

Grasp frame (TCP, object frame coordinates): origin = contact midpoint; x = unit
vector from contact 1 to contact 2; **approach z at ω = 0** = the reference direction
z_ref rotated about x by an angle α ~ U[0, 2π) drawn per grasp from the unit's
generator (after sampling, one draw per kept grasp); z_ref is only a deterministic
origin for α: the unit vector perpendicular to x closest to −z of the object frame
(−z projected onto the plane ⊥ x; if x is parallel to z, −y projected instead).
y = z × x. So the ω = 0 approach is uniform about the contact axis and carries no
trace of the object frame's axes: the tested orientations ω_k = α + k·30° (relative to
z_ref) are not quantised to multiples of 30° of any fixed direction. Orientation ω_k
rotates the frame about its x-axis: T_obj_tcp(ω) = T_obj_tcp · Rx(ω), contacts unchanged.
The 12-bit mask tells which ω_k (relative to the stored ω = 0) leave the open gripper
collision-free with the object.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from homegrasp.pipeline.io.objects import GraspTable, read_hulls, read_object, write_grasps
from homegrasp.pipeline.stage import Stage, UnitContext, UnitLayout, UnitRejected
from homegrasp.schemas.config.grasps import GraspSamplingConfig
from homegrasp.schemas.conventions import make_transform, orientation_angles, rotation_about_x
from homegrasp.schemas.objects import GRASP_TABLE_LAYOUT, GraspSummary
from homegrasp.schemas.tolerances import MIN_GRASP_WIDTH_M, UNIT_Z_SLACK
from homegrasp.stages.sampling import sample_triangles
from homegrasp.stages.sim.gripper_collision import (
    box_gripper,
    convex_gripper,
    obstacle_from_hulls,
    pieces_collide,
    poses_collide,
)
from homegrasp.stages.sim.gripper_model import GripperModel, load_gripper

from .force_closure import robust_force_closure
from .object_metrics import grasp_difficulty
from .object_preparation import list_units as prepared_units

__all__ = ["STAGE", "sample_surface", "cone_axes", "sample_antipodal_grasps", "grasp_frames",
           "reference_frames", "draw_approach_angles", "approach_angles", "collision_free_mask", "APPROACH_RULE"]

APPROACH_RULE = ("z(omega=0) = z_ref rotated about x by alpha ~ U[0, 2pi), one draw per grasp from the unit "
                 "generator; z_ref = unit vector perpendicular to x closest to -z_obj (else -y_obj)")


def sample_surface(mesh: trimesh.Trimesh, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """n points uniform by area: (points (n, 3) m, outward face normals (n, 3)), object frame."""
    points, face = sample_triangles(mesh.triangles, mesh.area_faces, n, rng)
    return points, np.asarray(mesh.face_normals[face], dtype=np.float64)


def cone_axes(inward: np.ndarray, k: int, mu: float, rng: np.random.Generator) -> np.ndarray:
    """k unit directions per row, uniform on the spherical cap of half-angle atan(mu) around
    ``inward`` (n, 3) unit vectors. Returns (n, k, 3)."""
    n = len(inward)
    cos_a = np.cos(np.arctan(mu))
    cos_t = rng.uniform(cos_a, 1.0, size=(n, k))
    phi = rng.uniform(0.0, 2 * np.pi, size=(n, k))
    sin_t = np.sqrt(1.0 - cos_t**2)
    helper = np.where(np.abs(inward[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    u = np.cross(inward, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(inward, u)
    return (cos_t[..., None] * inward[:, None] + sin_t[..., None] * (np.cos(phi)[..., None] * u[:, None]
                                                                      + np.sin(phi)[..., None] * v[:, None]))


def reference_frames(contacts: np.ndarray) -> np.ndarray:
    """(N, 2, 3) contacts (object frame, m) -> (N, 4, 4) reference TCP frames (α = 0).

    Origin = contact midpoint, x = unit vector contact 1 -> 2, z = z_ref (the unit vector
    perpendicular to x closest to -z of the object frame; -y if x is parallel to z),
    y = z × x. Only the origin of the approach angle α; never a stored frame by itself.
    """
    c1, c2 = contacts[:, 0], contacts[:, 1]
    x = c2 - c1
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    ref = np.where(np.abs(x[:, 2:3]) > 1.0 - UNIT_Z_SLACK, np.array([[0.0, -1.0, 0.0]]), np.array([[0.0, 0.0, -1.0]]))
    z = ref - np.einsum("ij,ij->i", ref, x)[:, None] * x
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=2)
    return make_transform(R, 0.5 * (c1 + c2))


def draw_approach_angles(n: int, rng: np.random.Generator) -> np.ndarray:
    """(n,) approach angles α ~ U[0, 2π) (rad) about each grasp's contact axis, from ``rng``."""
    return rng.uniform(0.0, 2.0 * np.pi, size=n)


def grasp_frames(contacts: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """(N, 2, 3) contacts and (N,) approach angles α (rad) -> (N, 4, 4) T_obj_tcp at ω = 0.

    T_obj_tcp = reference_frames(contacts) · Rx(α): the ω = 0 approach is z_ref rotated
    by α about the closing axis x (module docstring); contacts and origin unchanged.
    """
    alpha = np.asarray(alpha, dtype=np.float64).reshape(-1)
    if len(alpha) != len(contacts):
        raise ValueError(f"{len(contacts)} grasps but {len(alpha)} approach angles")
    return reference_frames(contacts) @ make_transform(rotation_about_x(alpha), np.zeros((len(alpha), 3)))


def approach_angles(T_obj_tcp: np.ndarray) -> np.ndarray:
    """(N, 4, 4) T_obj_tcp at ω = 0 -> (N,) α in [0, 2π) (rad): the angle of the ω = 0 approach
    z about x, measured from z_ref (positive towards -y_ref, as Rx). Inverse of ``grasp_frames`` for the angle."""
    T = np.asarray(T_obj_tcp, dtype=np.float64).reshape(-1, 4, 4)
    x, z = T[:, :3, 0], T[:, :3, 2]
    c2 = T[:, :3, 3] + x                       # any point on the axis beyond the midpoint
    ref = reference_frames(np.stack([T[:, :3, 3] - x, c2], axis=1))
    cos_a = np.einsum("ij,ij->i", z, ref[:, :3, 2])
    sin_a = -np.einsum("ij,ij->i", z, ref[:, :3, 1])
    return np.mod(np.arctan2(sin_a, cos_a), 2.0 * np.pi)


def collision_free_mask(T_obj_tcp: np.ndarray, gripper: GripperModel, hulls: list[np.ndarray], n_orientations: int = 12,
                        widths: np.ndarray | None = None) -> np.ndarray:
    """(N,) uint16: bit k set iff the fully open gripper at T_obj_tcp · Rx(ω_k) does not touch the hulls.

    A box preset is tested as its fcl boxes; a hand from its description as its convex
    pieces at ``max_opening_m``, placed where the open hand stands for a grasp of width
    ``widths`` (N,) (m; needed when the TCP moves with the opening: ``T_tcp_open``), so the
    pads' width, the palm and the curled links decide how deep the hand reaches."""
    N = len(T_obj_tcp)
    if N == 0:
        return np.zeros(0, dtype=np.uint16)
    Rx = make_transform(rotation_about_x(orientation_angles(n_orientations)), np.zeros((n_orientations, 3)))
    obstacle = obstacle_from_hulls(hulls)
    if gripper.spec is not None:
        T = np.einsum("nij,kjl->nkil", T_obj_tcp, Rx).reshape(-1, 4, 4)
        hit = poses_collide(box_gripper(gripper.spec), T, gripper.max_opening_m, obstacle).reshape(N, n_orientations)
    else:
        if widths is None:
            raise ValueError(f"{gripper.name}: the grasp widths are needed to place the open hand")
        T_open = gripper.T_tcp_open(widths)
        T = np.einsum("nij,kjl,nlm->nkim", T_obj_tcp, Rx, T_open).reshape(-1, 4, 4)
        hand = convex_gripper(gripper.pieces(gripper.max_opening_m), gripper.max_opening_m)
        hit = pieces_collide(hand, T, obstacle).reshape(N, n_orientations)
    bits = (1 << np.arange(n_orientations)).astype(np.uint16)
    return ((~hit) * bits).sum(axis=1).astype(np.uint16)


def sample_antipodal_grasps(mesh: trimesh.Trimesh, cfg: GraspSamplingConfig, max_opening_m: float,
                            rng: np.random.Generator) -> dict[str, np.ndarray | int]:
    """Antipodal grasps on ``mesh`` (object frame, m).

    Returns dict: contacts (N, 2, 3) f64, width (N,) f64, eps_fc (N,) f64, plus
    n_attempts (contact points tried) and n_eps_evaluations (perturbed copies scored).
    """
    mu_s = cfg.sampling_friction
    cos_a = np.cos(np.arctan(mu_s))
    intersector = mesh.ray
    contacts, widths, eps_all = [], [], []
    attempts = evals = 0
    n_kept = 0
    while n_kept < cfg.target_count and attempts < cfg.max_attempts:
        B = min(cfg.batch_contacts, cfg.max_attempts - attempts)
        attempts += B
        p1, n1 = sample_surface(mesh, B, rng)
        axes = cone_axes(-n1, cfg.axes_per_contact, mu_s, rng).reshape(-1, 3)          # (B*k, 3)
        starts = np.repeat(p1, cfg.axes_per_contact, axis=0)
        origins = starts + cfg.contact_offset_m * axes
        tri, ray, loc = intersector.intersects_id(origins, axes, multiple_hits=False, return_locations=True)
        p2 = np.full_like(origins, np.nan)
        n2 = np.zeros_like(origins)
        p2[ray] = loc
        n2[ray] = mesh.face_normals[tri]
        hit = np.zeros(len(origins), dtype=bool)
        hit[ray] = True
        width = np.linalg.norm(np.nan_to_num(p2) - starts, axis=1)
        ok = hit & (np.einsum("ij,ij->i", n2, axes) >= cos_a) & (width <= max_opening_m) & (width > MIN_GRASP_WIDTH_M)
        eps = np.full(len(origins), -1.0)
        if ok.any():
            idx = np.flatnonzero(ok)
            eps[idx] = robust_force_closure(mesh, 0.5 * (starts[idx] + p2[idx]), axes[idx], max_opening_m,
                                            cfg.robustness, rng, intersector)
            evals += len(idx) * cfg.robustness.samples
        eps = eps.reshape(B, cfg.axes_per_contact)
        best = eps.argmax(axis=1)                   # first best on ties: deterministic
        keep = eps[np.arange(B), best] >= 0.0
        rows = np.flatnonzero(keep) * cfg.axes_per_contact + best[keep]
        contacts.append(np.stack([starts[rows], p2[rows]], axis=1))
        widths.append(width[rows])
        eps_all.append(eps[keep, best[keep]])
        n_kept += int(keep.sum())
    contacts_a = np.concatenate(contacts)[: cfg.target_count] if contacts else np.zeros((0, 2, 3))
    width_a = np.concatenate(widths)[: cfg.target_count] if widths else np.zeros(0)
    eps_a = np.concatenate(eps_all)[: cfg.target_count] if eps_all else np.zeros(0)
    return {"contacts": contacts_a, "width": width_a, "eps_fc": eps_a, "n_attempts": attempts,
            "n_eps_evaluations": evals}


def grasp_table(object_id: str, mesh: trimesh.Trimesh, hulls: list[np.ndarray], config, rng: np.random.Generator,
                cache_dir: Path | None = None) -> GraspTable:
    """Sample, frame and collision-check the grasps of one object (pure computation)."""
    cfg = config.grasps
    gripper = load_gripper(config.gripper, cache_dir)
    s = sample_antipodal_grasps(mesh, cfg, gripper.max_opening_m, rng)
    # One approach angle per kept grasp, drawn after sampling (contacts and ε_FC do not depend on it).
    alpha = draw_approach_angles(len(s["width"]), rng)
    T = grasp_frames(s["contacts"], alpha) if len(s["width"]) else np.zeros((0, 4, 4))
    mask = collision_free_mask(T, gripper, hulls, cfg.orientations, np.asarray(s["width"]))
    summary = GraspSummary(object_id=object_id, n_grasps=len(s["width"]), n_attempts=int(s["n_attempts"]),
                           n_eps_evaluations=int(s["n_eps_evaluations"]), difficulty=grasp_difficulty(s["eps_fc"]),
                           fc_threshold=cfg.fc_threshold, gripper=gripper.name, max_opening_m=gripper.max_opening_m,
                           approach_rule=APPROACH_RULE)
    return GraspTable(object_id=object_id, contacts=s["contacts"], width=s["width"], eps_fc=s["eps_fc"],
                      T_obj_tcp=T, collision_free=mask, summary=summary)


def load_prepared_mesh(unit_dir: Path) -> trimesh.Trimesh:
    """The prepared visual mesh (object frame, m) of an ``objects.prepare`` unit."""
    rec = read_object(unit_dir)
    mesh = trimesh.load(str(Path(unit_dir) / rec.files.visual), force="mesh", process=False)
    return trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)


def list_units(config) -> list[str]:
    return prepared_units(config)


def run_unit(ctx: UnitContext) -> None:
    if ctx.key not in ctx.inputs.keys("objects.prepare"):
        raise UnitRejected(f"object {ctx.key} was not prepared (rejected or failed upstream)")
    unit_dir = ctx.inputs.unit_dir("objects.prepare", ctx.key)
    mesh = load_prepared_mesh(unit_dir)
    hulls = read_hulls(unit_dir)
    table = grasp_table(ctx.key, mesh, hulls, ctx.config, ctx.rng, ctx.cache_dir)
    write_grasps(ctx.out_dir, table)
    ctx.count("grasps", len(table))
    ctx.count("eps_fc_evaluations", table.summary.n_eps_evaluations)


STAGE = Stage(
    name="objects.grasps",
    inputs=("objects.prepare",),
    config_sections=("grasps", "gripper"),
    version="2",  # 2: the omega = 0 approach is drawn uniformly about the contact axis (was a fixed rule)
    list_units=list_units,
    run_unit=run_unit,
    # Each object's grasps read only that object's preparation, so preparing another
    # object (e.g. a new set) does not invalidate them.
    unit_inputs=lambda config, key: {"objects.prepare": [key]},
    layouts=(UnitLayout("grasps", GRASP_TABLE_LAYOUT),),
    description="Antipodal grasps with robust force closure and the 12-orientation collision-free mask; one unit per object.",
)
