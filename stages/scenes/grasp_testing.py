"""Algorithm 5.2 (SPEC §5): test grasps in a settled scene, 12 orientations each, with outcome causes.

One trial per orientation, judged by the same rules in both designs:

1. ``pose_collides``: the open gripper at the grasp pose penetrates any body
   (furniture, floor, another object or the target) deeper than
   ``contact_tolerance_m``.
2. ``approach_collides``: the open gripper, moved linearly along +z from the
   pre-grasp pose ``pregrasp_distance_m`` back, makes such a contact before arrival.
3. Close both pads with velocity motors limited to ``max_force_n``; lift the
   gripper ``lift_distance_m`` vertically. ``retreat_collides``: during the lift
   the palm penetrates any non-target body, a pad penetrates a non-target body other
   than one it has touched without a break since the lift began, or the target
   penetrates a body it was not resting on (or any body once it had come free).
4. After a short hold: the gripper touching furniture or the floor →
   ``grasped_furniture``; the target touching only the gripper and risen by at least
   ``success_min_rise_m`` → ``success``; the gripper touching another object →
   ``grasped_other_object``; otherwise ``failed_to_grasp``.
A grasp wider than the gripper's maximum opening is ``too_wide`` without physics.

Designs:
- ``reference_mode``: the straightforward design; every orientation runs one full
  trial (pose check, approach, full closing time, lift, hold) with every object
  dynamic.
- fast (default): the fcl prefilter (``stages.grasp_prefilter``) decides rules 1-2
  (and a certain rule-3 hit of the palm) geometrically; survivors start at the grasp
  pose (the approach is known to be free) in a world where only the target, the
  objects touching it (transitively) and the objects reaching between the pads are
  dynamic -- all others are static (loaded with a fixed base, once per tested
  target) but still count as collisions; the closing ends when the pads stall, and a
  trial stops as soon as its outcome is known. Every trial starts from one saved
  state of its world (restored, freed when the world closes).
  Why not switch the neighbours' mass to 0 and back in one world: measured with
  pybullet 3.2.7, a body whose mass went 0 and back behaves differently in later
  grasps (same reported dynamics), which changed labels.
Both designs solve contact pairs in a deterministic (sorted) order, so a trial restored
from the saved state does not depend on the trials that ran before it.

Frames: world z up (m); grasp poses are T_world_tcp (x closing axis, z approach).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from homegrasp.schemas.config.grasp_test import GraspTestConfig
from homegrasp.schemas.conventions import orientation_angles, rotation_about_x
from homegrasp.schemas.gripper import GripperSpec
from homegrasp.schemas.outcomes import Outcome
from homegrasp.stages.scenes.grasp_prefilter import (
    UNDECIDED,
    closed_lift_collides,
    closing_volume_owners,
    prefilter_models,
    prefilter_outcomes,
    scene_obstacles,
)
from homegrasp.stages.sim.gripper_sim import (
    GripperBody,
    bodies_within,
    has_mesh_shape,
    link_bodies,
    pad_bodies,
    pad_states,
)
from homegrasp.stages.sim.physics import PhysicsWorld
from homegrasp.stages.sim.scene_model import SettledScene


@dataclass
class _Sim:
    """One loaded pybullet world of the tester and the trials' saved start state."""

    world: PhysicsWorld
    floor: int
    furniture: int
    bodies: dict[int, int]
    gripper: GripperBody
    state: int
    raw: _RawCalls

    def close(self) -> None:
        if self.world.client is not None:
            self.world.remove_state(self.state)
            self.world.close()


# Simulated seconds the freshly loaded scene settles before the trials' saved state is
# taken: re-created contacts find their rest first, so every trial starts calm.
SETTLE_BEFORE_TRIALS_S = 0.05


@dataclass
class GraspTestResult:
    """Outcomes of ``n`` grasps × ``n_orient`` orientations.

    outcomes: (n, n_orient) uint8 ``schemas.outcomes.Outcome`` codes.
    cpu_s: process CPU seconds by step ("prefilter": the geometric decisions and the choice
    of the dynamic bodies, "physics": the trials, "world_build": loading the target's world
    with static neighbours).
    counters: orientations by how they were decided ("too_wide", "prefiltered",
    "physics_trials"; "unsimulated": undecided but left out by ``simulate``), "physics_steps"
    and "worlds_built".
    """

    outcomes: np.ndarray
    cpu_s: dict[str, float] = field(default_factory=dict)
    counters: dict[str, int] = field(default_factory=dict)


def orientation_poses(T_world_tcp: np.ndarray, n_orient: int) -> np.ndarray:
    """(n, 4, 4) grasp poses at ω = 0 -> (n, n_orient, 4, 4) poses rotated by ω_k about their x-axis."""
    T = np.asarray(T_world_tcp, dtype=np.float64).reshape(-1, 4, 4)
    R = np.eye(4)[None].repeat(n_orient, axis=0)
    R[:, :3, :3] = rotation_about_x(orientation_angles(n_orient))
    return T[:, None] @ R[None]


def circular_success_runs(outcomes_row: np.ndarray) -> list[tuple[int, int]]:
    """Runs of neighbouring successful orientations, circular (the last neighbours the first).

    outcomes_row: (n_orient,) uint8 outcome codes of one grasp.
    Returns [(run_index, median orientation index)], runs numbered in the order of their
    median index. The median of a run of even length is its lower middle element
    (counted from the run's start); a full circle of successes is one run starting at 0.
    """
    success = np.asarray(outcomes_row) == Outcome.SUCCESS
    n = len(success)
    if not success.any():
        return []
    if success.all():
        return [(0, (n - 1) // 2)]
    start = int(np.flatnonzero(~success)[0])  # scan from a failure so no run straddles the scan start
    runs: list[list[int]] = []
    current: list[int] = []
    for k in range(1, n + 1):
        idx = (start + k) % n
        if success[idx]:
            current.append(idx)
        elif current:
            runs.append(current)
            current = []
    if current:
        runs.append(current)
    medians = sorted(run[(len(run) - 1) // 2] for run in runs)
    return list(enumerate(medians))


class GraspTester:
    """Grasp testing in one settled scene. Use as a context manager (owns a pybullet world).

    scene:   the settled scene (objects at their settled poses, hulls scaled).
    gripper: the gripper description (boxes in the TCP frame).
    cfg:     ``GraspTestConfig`` (``reference_mode`` selects the straightforward design).
    """

    def __init__(self, scene: SettledScene, gripper: GripperSpec, cfg: GraspTestConfig):
        self.scene = scene
        self.spec = gripper
        self.cfg = cfg
        self._main = self._build_sim(frozenset(), None)  # every object dynamic
        try:
            self._activate(self._main)
            self._analyse()
        except Exception:
            self._main.close()
            raise

    # -- setup ---------------------------------------------------------------------------------
    def _build_sim(self, static: frozenset[int], T_world_obj: dict[int, np.ndarray] | None) -> _Sim:
        """A loaded world: floor, furniture, objects (those in ``static`` with a fixed base),
        the gripper; settled briefly and saved as the trials' start state."""
        cfg = self.cfg
        w = PhysicsWorld(time_step_s=cfg.time_step_s, solver_iterations=cfg.solver_iterations)
        try:
            # Joint/constraint error reduction (not contacts): pybullet's 0.2 lets the carrying
            # constraint lag ~4 steps behind a moving target (~6 mm at 0.35 m/s); 0.9 keeps it < 0.2 mm.
            w.client.setPhysicsEngineParameter(erp=cfg.constraint_erp)
            # Contact pairs solved in a sorted order, not in the order the broadphase's pair
            # cache happened to create them: measured, without this a restored trial of a
            # compound (multi-hull) object depends on the trials run before it (another final
            # pose, and for marginal grips another label).
            w.client.setPhysicsEngineParameter(deterministicOverlappingPairs=1)
            floor = w.load_floor()
            furniture = w.load_urdf(self.scene.furniture.urdf_path, fixed=True)
            bodies: dict[int, int] = {}
            for obj in self.scene.objects:
                T = obj.T_world_obj if T_world_obj is None else T_world_obj[obj.instance]
                if obj.instance in static:
                    # Static at load time: switching the mass of a loaded body to 0 and back
                    # leaves hidden state that changes its later grasps (measured), so never toggle.
                    body = w.load_urdf(obj.urdf_path, T, scale=obj.scale, fixed=True)
                    w.set_friction(body, 1.0, 0.001, 0.001)
                else:
                    body = w.load_object(obj.urdf_path, T, obj.scale)
                bodies[obj.instance] = body
            gripper = GripperBody(w, self.spec, cfg.gripper_friction, min(cfg.max_force_n, self.spec.max_force_n),
                                  cfg.constraint_max_force_n)
            w.step(w.steps_for(SETTLE_BEFORE_TRIALS_S))
            return _Sim(world=w, floor=floor, furniture=furniture, bodies=bodies, gripper=gripper,
                        state=w.save_state(), raw=_RawCalls.of(w))
        except Exception:
            w.close()
            raise

    def _activate(self, sim: _Sim) -> None:
        self._sim = sim
        self.world, self.floor, self.furniture = sim.world, sim.floor, sim.furniture
        self.bodies, self.gripper, self._base_state = sim.bodies, sim.gripper, sim.state

    def _analyse(self) -> None:
        w, cfg = self.world, self.cfg
        self.instance_of = {b: i for i, b in self.bodies.items()}
        self.T_world_obj = {i: w.pose(b) for i, b in self.bodies.items()}
        # Which objects touch which (at the trials' start state): a moved target moves these.
        self._sim.raw.detect_collisions()
        self.touching: dict[int, set[int]] = {}
        for i, b in self.bodies.items():
            near = bodies_within(self._sim.raw.contacts(bodyA=b), cfg.touch_distance_m)
            self.touching[i] = {self.instance_of[x] for x in near if x in self.instance_of}
        # Box-primitive objects meet the gripper's boxes exactly (box-box); meshes with margins.
        margin = {i: cfg.mesh_collision_margin_m if has_mesh_shape(w.client, b) else 0.0
                  for i, b in self.bodies.items()}
        self.obstacles = scene_obstacles(self.scene, self.T_world_obj, margin, cfg.box_collision_margin_m)
        self.models = prefilter_models(self.spec, cfg.pregrasp_distance_m, cfg.contact_tolerance_m)
        self.steps = {
            "approach": w.steps_for(cfg.pregrasp_distance_m / cfg.approach_speed_m_s),
            "close": w.steps_for(cfg.close_time_s),
            "lift": w.steps_for(cfg.lift_distance_m / cfg.lift_speed_m_s),
            "hold": w.steps_for(cfg.hold_time_s),
            "stall": max(1, w.steps_for(cfg.stall_time_s)),
        }

    def close(self) -> None:
        if self._sim is not self._main:
            self._sim.close()
        self._main.close()

    def __enter__(self) -> GraspTester:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def saved_states(self) -> int:
        """Snapshots this tester holds (1 while open: the trials' start state of its world)."""
        return len(self._main.world._states) if self._main.world.client is not None else 0

    # -- public API -------------------------------------------------------------------------------
    def test(self, instance: int, T_world_tcp: np.ndarray, widths: np.ndarray,
             rng: np.random.Generator, simulate: np.ndarray | None = None) -> GraspTestResult:
        """Test grasps on object ``instance``.

        T_world_tcp: (n, 4, 4) float64 grasp poses at ω = 0 (world, m), already scaled.
        widths:      (n,) float64 grasp widths (m), already scaled.
        rng:         the unit's generator; the trials are deterministic and draw nothing
                     from it (kept in the signature so a stochastic trial variant stays
                     seeded).
        simulate:    optional (n,) bool, the grasps whose outcomes the caller will use
                     (default: all). The others are decided as far as the geometry goes
                     (too_wide, prefilter) but get no physics trial: their undecided
                     orientations stay ``UNDECIDED`` (255). The trial world (which bodies
                     are static) is chosen from *all* n grasps, so a grasp's outcome does
                     not depend on which others are simulated.
        Returns outcomes (n, n_orient) uint8 plus CPU seconds and counters.
        """
        del rng
        if instance not in self.bodies:
            raise KeyError(f"no object instance {instance} in scene {self.scene.scene_id}")
        cfg = self.cfg
        T = np.asarray(T_world_tcp, dtype=np.float64).reshape(-1, 4, 4)
        widths = np.asarray(widths, dtype=np.float64).reshape(-1)
        n, k = len(T), cfg.orientations
        outcomes = np.full((n, k), UNDECIDED, dtype=np.uint8)
        too_wide = widths > self.spec.max_opening_m
        outcomes[too_wide] = Outcome.TOO_WIDE
        poses = orientation_poses(T, k)
        todo = np.argwhere(~too_wide[:, None].repeat(k, axis=1))  # (m, 2) grasp, orientation
        counters = {"too_wide": int(too_wide.sum()) * k, "prefiltered": 0, "physics_trials": 0, "physics_steps": 0}
        cpu = {"prefilter": 0.0, "physics": 0.0, "world_build": 0.0}
        if len(todo) and not cfg.reference_mode:
            t0 = time.process_time()
            codes = prefilter_outcomes(self.models, poses[todo[:, 0], todo[:, 1]], self.obstacles, instance,
                                       cfg.lift_distance_m)
            outcomes[todo[:, 0], todo[:, 1]] = codes
            decided = codes != UNDECIDED
            counters["prefiltered"] = int(decided.sum())
            todo = todo[~decided]
            cpu["prefilter"] = time.process_time() - t0
        t0, prefilter_s = time.process_time(), cpu["prefilter"]
        run = np.ones(n, dtype=bool) if simulate is None else np.asarray(simulate, dtype=bool).reshape(n)
        counters["unsimulated"] = int((~run[todo[:, 0]]).sum()) if len(todo) else 0
        if len(todo) and not cfg.reference_mode:
            if run[todo[:, 0]].any():
                # over every undecided orientation, simulated or not (fcl geometry: prefilter time)
                t_geom = time.process_time()
                dynamic = self._dynamic_set(instance, poses[todo[:, 0], todo[:, 1]])
                cpu["prefilter"] += time.process_time() - t_geom
                static = frozenset(self.bodies) - dynamic
                if static:  # a world of this target where the other bodies are static
                    t_build = time.process_time()
                    self._activate(self._build_sim(static, self.T_world_obj))
                    counters["worlds_built"] = 1
                    cpu["world_build"] = time.process_time() - t_build
        todo = todo[run[todo[:, 0]]] if len(todo) else todo
        try:
            for g, o in todo:
                code, steps = self._trial(instance, poses[g, o])
                outcomes[g, o] = code
                counters["physics_trials"] += 1
                counters["physics_steps"] += steps
        finally:
            if self._sim is not self._main:
                self._sim.close()
                self._activate(self._main)
        cpu["physics"] = time.process_time() - t0 - cpu["world_build"] - (cpu["prefilter"] - prefilter_s)
        return GraspTestResult(outcomes=outcomes, cpu_s=cpu, counters=counters)

    # -- one trial --------------------------------------------------------------------------------
    def _dynamic_set(self, instance: int, T_world_tcp: np.ndarray) -> set[int]:
        """Target + objects reaching between the pads at any of the (m, 4, 4) poses, closed
        over the touching relation (the closure of the union is the union of the closures,
        so one batched query serves every orientation of the target)."""
        seeds = {instance}.union(*closing_volume_owners(self.models, T_world_tcp, self.obstacles))
        out: set[int] = set()
        stack = list(seeds)
        while stack:
            i = stack.pop()
            if i in out:
                continue
            out.add(i)
            stack.extend(self.touching[i] - out)
        return out

    def _penetrating(self, body: int) -> set[int]:
        """Bodies ``body`` penetrates deeper than the contact tolerance (after the last step)."""
        return bodies_within(self._sim.raw.contacts(bodyA=body), -self.cfg.contact_tolerance_m)

    def _pad_contacts(self) -> set[tuple[int, int]]:
        """(pad link 0/1, other body) the gripper's pads touch (after the last step)."""
        return pad_bodies(self._sim.raw.contacts(bodyA=self.gripper.body), self.cfg.touch_distance_m)

    def _trial(self, instance: int, T_world_tcp: np.ndarray) -> tuple[int, int]:
        """Run one orientation; returns (outcome code, physics steps taken).

        The per-step queries go through calls bound once per world (``_RawCalls``) and read
        the contact rows as pybullet returns them (``gripper_sim.bodies_within`` and
        friends), one query per body and step; the decisions are the rules of the module
        docstring.
        """
        cfg, w, grip, raw = self.cfg, self.world, self.gripper, self._sim.raw
        step, contacts_of = raw.step, raw.contacts
        reference = cfg.reference_mode
        target = self.bodies[instance]
        gbody = grip.body
        touch, deep_m = cfg.touch_distance_m, -cfg.contact_tolerance_m
        w.restore_state(self._base_state)
        steps = 0
        label: int | None = None

        if reference:
            grip.teleport(T_world_tcp)
            raw.detect_collisions()
            if self._penetrating(gbody):
                label = Outcome.POSE_COLLIDES
            z_axis = T_world_tcp[:3, 2]
            T_pre = T_world_tcp.copy()
            T_pre[:3, 3] -= cfg.pregrasp_distance_m * z_axis
            grip.teleport(T_pre)
            grip.hold_open()
            raw.detect_collisions()
            if label is None and self._penetrating(gbody):
                label = Outcome.APPROACH_COLLIDES
            n = self.steps["approach"]
            for s in range(1, n + 1):
                T_s = T_pre.copy()
                T_s[:3, 3] += (s / n) * cfg.pregrasp_distance_m * z_axis
                grip.drive_to(T_s)
                step()
                steps += 1
                if label is None and self._penetrating(gbody):
                    label = Outcome.APPROACH_COLLIDES
        else:
            grip.teleport(T_world_tcp)

        # Close.
        z_target0 = w.pose(target)[:3, 3].copy()
        grip.close(cfg.close_speed_m_s)
        stalled, shut = 0, False
        open_m, closed_m, stall_v, stall_n = grip.spec.max_opening_m, cfg.closed_opening_m, cfg.stall_speed_m_s, \
            self.steps["stall"]
        joint_states, gripper_joints = raw.joint_states, [0, 1]
        for s in range(self.steps["close"]):
            step()
            steps += 1
            if reference:
                continue
            q0, q1, v0, v1 = pad_states(joint_states(gbody, gripper_joints))
            if open_m - (q0 + q1) < closed_m:
                shut = True
                break
            stalled = stalled + 1 if (s >= 2 and abs(v0) < stall_v and abs(v1) < stall_v) else 0
            if stalled >= stall_n:
                break
        if shut:
            moved = np.linalg.norm(w.pose(target)[:3, 3] - z_target0)
            if moved < cfg.moved_target_m and not closed_lift_collides(
                    self.models, T_world_tcp[None], self.obstacles, cfg.lift_distance_m)[0]:
                return Outcome.FAILED_TO_GRASP, steps

        # Lift.
        raw.detect_collisions()
        # What each pad touches when the lift begins is a grasp, not a retreat collision,
        # for as long as that pad keeps touching it (once it has separated, e.g. lifted off
        # the support board, meeting that body again is a collision). The palm holds
        # nothing and is never excused, not even against a body a pad touches: the
        # furniture is one body, and a pad on the lower board must not excuse the palm
        # hitting the board above.
        excused_pads = self._pad_contacts() - {(0, target), (1, target)}
        excused_target = bodies_within(contacts_of(bodyA=target), touch) - {gbody}
        z_start = w.pose(target)[2, 3]
        freed = False
        n = self.steps["lift"]
        x, y, z0 = (float(v) for v in T_world_tcp[:3, 3])
        quat = grip.drive_quaternion(T_world_tcp)
        for s in range(1, n + 1):
            # The same numbers as T_s = T_world_tcp with T_s[2, 3] += (s / n) * lift.
            grip.drive_position([x, y, z0 + (s / n) * cfg.lift_distance_m], quat)
            step()
            steps += 1
            if label is not None:
                continue
            g_rows = contacts_of(bodyA=gbody)
            excused_pads &= pad_bodies(g_rows, touch)
            hit = {(link, b) for link, b in link_bodies(g_rows, deep_m) if b != target} - excused_pads
            t_rows = contacts_of(bodyA=target)
            if not (bodies_within(t_rows, touch) - {gbody}):
                freed = True
            t_hit = bodies_within(t_rows, deep_m) - {gbody}
            if hit or (t_hit - excused_target) or (freed and t_hit):
                label = Outcome.RETREAT_COLLIDES
                if not reference:
                    return label, steps
        for _ in range(self.steps["hold"]):
            step()
            steps += 1
        if label is not None:
            return label, steps

        # Judge.
        held = bodies_within(contacts_of(bodyA=gbody), touch)
        if self.floor in held or self.furniture in held:
            return Outcome.GRASPED_FURNITURE, steps
        target_touch = bodies_within(contacts_of(bodyA=target), touch)
        rise = w.pose(target)[2, 3] - z_start
        if gbody in target_touch and not (target_touch - {gbody}) and rise >= cfg.success_min_rise_m:
            return Outcome.SUCCESS, steps
        if held - {target}:
            return Outcome.GRASPED_OTHER_OBJECT, steps
        return Outcome.FAILED_TO_GRASP, steps


@dataclass(frozen=True)
class _RawCalls:
    """The pybullet calls a trial makes every step, bound once to a world's client."""

    step: Callable[..., Any]
    contacts: Callable[..., Any]
    joint_states: Callable[..., Any]
    detect_collisions: Callable[..., Any]

    @classmethod
    def of(cls, world: PhysicsWorld) -> _RawCalls:
        return cls(step=world.bound("stepSimulation"), contacts=world.bound("getContactPoints"),
                   joint_states=world.bound("getJointStates"),
                   detect_collisions=world.bound("performCollisionDetection"))
