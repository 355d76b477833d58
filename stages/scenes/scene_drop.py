"""Algorithm 5.1 lines 1-14 (SPEC §4): drop objects one at a time onto a furniture unit.

The world is a ``PhysicsWorld`` holding the floor (z = 0) and the static furniture
at the origin. Each attempt draws an object of the split, a scale s ~ U[0.8, 1.2],
a workspace (by area) and a position in it, an orientation (upright with random yaw
with probability 0.5, else uniformly random), lowers it so its lowest hull point is
0.01 m above the workspace, and settles the world for at most 3.0 s of simulated
time (earlier once everything rests). Objects still faster than 0.1 m/s, off their
workspace, overhanging its edge or interpenetrating another body are removed, and
the removal is recorded with its reason. After the last attempt, a final settle (and
check) follows while the last check removed anything, so the stored scene -- which is
rendered and grasp-tested -- is the world at rest without the removed objects.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from homegrasp.schemas.config.scenes import DropConfig
from homegrasp.schemas.conventions import make_transform
from homegrasp.schemas.outcomes import SEG_FIRST_OBJECT, SEG_FLOOR, SEG_FURNITURE
from homegrasp.schemas.shard import Removal
from homegrasp.stages.sim.physics import PhysicsError, PhysicsWorld
from homegrasp.stages.sim.scene_model import FurnitureModel, PlacedObject, SettledScene

# (rng) -> (workspace index, (3,) xyz on the workspace surface, world m)
SamplePosition = Callable[[np.random.Generator], tuple[int, np.ndarray]]
# (workspace index, (n, 2) world xy) -> (n,) bool inside that workspace's polygon
WorkspaceContains = Callable[[int, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class CandidateObject:
    """A prepared object the drop may place (unscaled, object frame = centre of mass)."""

    object_id: str
    urdf_path: Path
    hulls: tuple[np.ndarray, ...]    # (k_i, 3) hull vertices, object frame, m
    mass_kg: float
    friction: tuple[float, float, float] = (1.0, 0.001, 0.001)  # lateral, rolling, spinning


@dataclass
class DropResult:
    scene: SettledScene
    bodies: dict[int, int]               # instance -> pybullet body id in the drop world
    removals: list[Removal]
    n_requested: int
    n_attempts: int
    workspace_heights: dict[int, float] = field(default_factory=dict)  # instance -> z of its workspace


def number_of_objects(lambda_o: float, cfg: DropConfig, rng: np.random.Generator) -> int:
    """n_o ~ Poisson(λ_o) clipped to [min_objects, max_objects] (eq. 5.1)."""
    return int(np.clip(rng.poisson(lambda_o), cfg.min_objects, cfg.max_objects))


def drop_orientation(upright_probability: float, rng: np.random.Generator) -> np.ndarray:
    """(3, 3) rotation: upright with uniform yaw with the given probability, else uniform on SO(3)."""
    if rng.random() < upright_probability:
        return Rotation.from_euler("z", rng.uniform(0.0, 2.0 * np.pi)).as_matrix()
    return Rotation.random(random_state=rng).as_matrix()


def world_points(hulls: Sequence[np.ndarray], T_world_obj: np.ndarray) -> np.ndarray:
    """All hull vertices (object frame, (k_i, 3) each) in the world frame: (sum k_i, 3) m."""
    pts = np.concatenate([np.asarray(h, dtype=np.float64).reshape(-1, 3) for h in hulls], axis=0)
    return pts @ T_world_obj[:3, :3].T + T_world_obj[:3, 3]


def drop_pose(hulls: Sequence[np.ndarray], R_world_obj: np.ndarray, xyz: np.ndarray, clearance_m: float) -> np.ndarray:
    """T_world_obj (4, 4): centre of mass above ``xyz`` (workspace point), rotated by
    R_world_obj, lowered so the lowest hull vertex is ``clearance_m`` above xyz[2]."""
    T = make_transform(R_world_obj, np.array([xyz[0], xyz[1], 0.0]))
    lowest = world_points(hulls, T)[:, 2].min()
    T[2, 3] = xyz[2] + clearance_m - lowest
    return T


class DropWorld:
    """A PhysicsWorld with the floor and a static furniture unit, plus the dropped objects."""

    def __init__(self, furniture: FurnitureModel, cfg: DropConfig, renderer: str = "tiny"):
        self.world = PhysicsWorld(time_step_s=cfg.time_step_s, renderer=renderer,
                                  solver_iterations=cfg.solver_iterations)
        try:
            self.floor = self.world.load_floor()
            self.furniture = self.world.load_urdf(furniture.urdf_path, fixed=True)
        except PhysicsError:
            self.world.close()
            raise
        self.static_bodies = (self.floor, self.furniture)

    def segment_of_body(self, bodies: dict[int, int]) -> dict[int, int]:
        """pybullet body id -> segment value (1 floor, 2 furniture, 3 + instance)."""
        out = {self.floor: SEG_FLOOR, self.furniture: SEG_FURNITURE}
        out.update({body: SEG_FIRST_OBJECT + inst for inst, body in bodies.items()})
        return out

    def close(self) -> None:
        self.world.close()

    def __enter__(self) -> DropWorld:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def settle(world: PhysicsWorld, bodies: Sequence[int], cfg: DropConfig) -> None:
    """Step for at most cfg.settle_time_s of simulated time; stop early once every body
    rests (slower than the rest-exit thresholds) at two consecutive checks."""
    chunk = max(1, world.steps_for(cfg.rest_check_interval_s))
    total = world.steps_for(cfg.settle_time_s)
    done, calm = 0, 0
    while done < total:
        n = min(chunk, total - done)
        world.step(n)
        done += n
        resting = True
        for b in bodies:
            lin, ang = world.velocity(b)
            if np.linalg.norm(lin) > cfg.rest_exit_speed_m_s or np.linalg.norm(ang) > cfg.rest_exit_angular_rad_s:
                resting = False
                break
        calm = calm + 1 if resting else 0
        if calm >= 2:
            return


def removal_reason(dw: DropWorld, body: int, others: Sequence[int], hulls: Sequence[np.ndarray], ws_index: int,
                    ws_height: float, contains: WorkspaceContains, cfg: DropConfig) -> str | None:
    """Why the settled object must go, or None if it stays (checked in this order)."""
    world = dw.world
    lin, _ = world.velocity(body)
    if np.linalg.norm(lin) > cfg.rest_speed_m_s:
        return "moving"
    T = world.pose(body)
    pts = world_points(hulls, T)
    # Below its workspace: it fell off (to the floor or a lower shelf). Resting on another
    # object (higher up) is clutter, not a departure.
    if pts[:, 2].min() < ws_height - cfg.workspace_height_tolerance_m:
        return "left_workspace"
    if not bool(np.asarray(contains(ws_index, T[None, :2, 3]))[0]):
        return "left_workspace"
    if not bool(np.all(contains(ws_index, pts[:, :2]))):
        return "overhangs"
    for other in (*dw.static_bodies, *others):
        d = world.min_distance(body, other, 0.0)
        if d is not None and d < -cfg.penetration_tolerance_m:
            return "interpenetrating"
    return None


def _remove_departed(dw: DropWorld, placed: list[dict], contains: WorkspaceContains, cfg: DropConfig,
                     removals: list[Removal]) -> tuple[list[dict], bool]:
    """Remove (from the world, recording the reason in ``removals``) every placed object that
    must go (``removal_reason``); returns the survivors in order and whether any went."""
    keep = []
    for p in placed:
        others = [q["body"] for q in placed if q is not p]
        reason = removal_reason(dw, p["body"], others, p["hulls"], p["ws"], p["z"], contains, cfg)
        if reason is None:
            keep.append(p)
        else:
            dw.world.remove_body(p["body"])
            removals.append(Removal(object_id=p["cand"].object_id, attempt=p["attempt"], reason=reason))
    return keep, len(keep) < len(placed)


def drop_objects(dw: DropWorld, scene_id: str, furniture: FurnitureModel, lambda_o: float,
                 candidates: Sequence[CandidateObject], sample_position: SamplePosition,
                 contains: WorkspaceContains, cfg: DropConfig, rng: np.random.Generator) -> DropResult:
    """Run Algorithm 5.1 lines 2-14 in ``dw`` and return the settled scene.

    candidates: the prepared objects of the split (drawn uniformly, with repetition
    across attempts). Raises ValueError when there is no candidate.
    Instances of the result are numbered 0..n-1 in placement order of the survivors.
    """
    if not candidates:
        raise ValueError("no object of this split to drop")
    world = dw.world
    n_req = number_of_objects(lambda_o, cfg, rng)
    max_attempts = cfg.attempts_per_object * n_req
    removals: list[Removal] = []
    placed: list[dict] = []  # body, candidate, scale, ws index, ws height
    removed = False          # did the last check remove an object (after the last settle)?
    attempts = 0
    while len(placed) < n_req and attempts < max_attempts:
        attempt = attempts
        attempts += 1
        cand = candidates[int(rng.integers(len(candidates)))]
        scale = float(rng.uniform(cfg.scale_min, cfg.scale_max))
        ws_index, xyz = sample_position(rng)
        R = drop_orientation(cfg.upright_probability, rng)
        hulls = tuple(np.asarray(h, dtype=np.float64) * scale for h in cand.hulls)
        T0 = drop_pose(hulls, R, np.asarray(xyz, dtype=np.float64), cfg.drop_clearance_m)
        try:
            body = world.load_object(cand.urdf_path, T0, scale, *cand.friction)
        except PhysicsError as exc:
            removals.append(Removal(object_id=cand.object_id, attempt=attempt, reason=f"load_failed: {exc}"))
            continue
        placed.append({"body": body, "cand": cand, "scale": scale, "ws": int(ws_index),
                       "z": float(xyz[2]), "hulls": hulls, "attempt": attempt})
        settle(world, [p["body"] for p in placed], cfg)
        # Check every present object: a newcomer may have knocked an earlier one off.
        placed, removed = _remove_departed(dw, placed, contains, cfg, removals)
    # The final settle: a last removal may have left a neighbour unsupported, so settle (and
    # check) again until a pass removes nothing. What is stored, rendered and grasp-tested is
    # then the world at rest. Bounded: every repeat removes at least one object.
    while removed and placed:
        settle(world, [p["body"] for p in placed], cfg)
        placed, removed = _remove_departed(dw, placed, contains, cfg, removals)

    objects, bodies, heights = [], {}, {}
    for inst, p in enumerate(placed):
        cand = p["cand"]
        objects.append(PlacedObject(instance=inst, object_id=cand.object_id, urdf_path=cand.urdf_path,
                                    scale=p["scale"], T_world_obj=world.pose(p["body"]), hulls=p["hulls"],
                                    mass_kg=world.mass(p["body"]), workspace_index=p["ws"]))
        bodies[inst] = p["body"]
        heights[inst] = p["z"]
    scene = SettledScene(scene_id=scene_id, furniture=furniture, objects=tuple(objects))
    return DropResult(scene=scene, bodies=bodies, removals=removals, n_requested=n_req, n_attempts=attempts,
                      workspace_heights=heights)
