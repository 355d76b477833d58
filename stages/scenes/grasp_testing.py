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

This module decides which orientations need physics and in which world; one trial, in its
phases (approach, close, lift, hold, judge), is ``grasp_trial``.

Frames: world z up (m); grasp poses are T_world_tcp (x closing axis, z approach).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from homegrasp.schemas.config.grasp_test import GraspTestConfig
from homegrasp.schemas.conventions import orientation_angles, rotation_about_x
from homegrasp.schemas.gripper import GripperSpec, RobotGripperSpec
from homegrasp.schemas.outcomes import Outcome
from homegrasp.stages.scenes.grasp_prefilter import (
    UNDECIDED,
    closed_lift_collides,
    closing_volume_owners,
    prefilter_models,
    prefilter_outcomes,
    scene_obstacles,
)
from homegrasp.stages.sim.gripper_model import GripperModel, load_gripper
from homegrasp.stages.sim.scene_model import SettledScene

from .grasp_trial import TrialWorld, load_trial_world, run_trial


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
    gripper: the gripper (a box preset or a hand from its robot description, the
             ``gripper:`` config value or its ``GripperModel``).
    cfg:     ``GraspTestConfig`` (``reference_mode`` selects the straightforward design).

    A hand whose TCP moves with the opening (a linkage) is tested where its open TCP stands
    for the grasp's width (``GripperModel.T_tcp_open``): the trials, the prefilter and the lift
    all see that pose, and the hand closes to the grasp with its base still.
    """

    def __init__(self, scene: SettledScene, gripper: GripperSpec | RobotGripperSpec | GripperModel,
                 cfg: GraspTestConfig):
        self.scene = scene
        self.hand = gripper if isinstance(gripper, GripperModel) else load_gripper(gripper)
        self.cfg = cfg
        self._main = load_trial_world(scene, self.hand, cfg, frozenset(), None)  # every object dynamic
        try:
            self._activate(self._main)
            self._analyse()
        except Exception:
            self._main.close()
            raise

    # -- setup ---------------------------------------------------------------------------------
    def _activate(self, tw: TrialWorld) -> None:
        self.trial_world = tw
        self.world, self.floor, self.furniture = tw.world, tw.floor, tw.furniture
        self.bodies, self.gripper = tw.bodies, tw.gripper

    def _analyse(self) -> None:
        w, cfg = self.world, self.cfg
        self.instance_of = {b: i for i, b in self.bodies.items()}
        self.T_world_obj = {i: w.pose(b) for i, b in self.bodies.items()}
        # Which objects touch which (at the trials' start state): a moved target moves these.
        w.calls.detect_collisions()
        self.touching: dict[int, set[int]] = {}
        for i, b in self.bodies.items():
            near = w.calls.contacts(b).bodies_within(cfg.touch_distance_m)
            self.touching[i] = {self.instance_of[x] for x in near if x in self.instance_of}
        # Box-primitive objects meet the gripper's boxes exactly (box-box); meshes with margins.
        margin = {i: cfg.mesh_collision_margin_m if w.has_mesh_shape(b) else 0.0 for i, b in self.bodies.items()}
        rounding = cfg.box_collision_margin_m if self.hand.spec is not None else 0.0  # grasp_prefilter's docstring
        self.obstacles = scene_obstacles(self.scene, self.T_world_obj, margin, rounding)
        self.models = prefilter_models(self.hand, cfg.pregrasp_distance_m, cfg.contact_tolerance_m)

    def close(self) -> None:
        if self.trial_world is not self._main:
            self.trial_world.close()
        self._main.close()

    def __enter__(self) -> GraspTester:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def saved_states(self) -> int:
        """Snapshots this tester holds (1 while open: the trials' start state of its world)."""
        return self._main.world.saved_state_count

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
        too_wide = widths > self.hand.max_opening_m
        outcomes[too_wide] = Outcome.TOO_WIDE
        poses = orientation_poses(T, k)
        if self.hand.spec is None:  # the open hand's TCP for each grasp's width
            poses = poses @ self.hand.T_tcp_open(np.minimum(widths, self.hand.max_opening_m))[:, None]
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
                    self._activate(load_trial_world(self.scene, self.hand, cfg, static, self.T_world_obj))
                    counters["worlds_built"] = 1
                    cpu["world_build"] = time.process_time() - t_build
        todo = todo[run[todo[:, 0]]] if len(todo) else todo
        if len(todo):
            self.gripper.prepare_rotations(poses[todo[:, 0], todo[:, 1]])  # one conversion for all trials
        try:
            for g, o in todo:
                code, steps = self.trial(instance, poses[g, o], float(widths[g]))
                outcomes[g, o] = code
                counters["physics_trials"] += 1
                counters["physics_steps"] += steps
        finally:
            if self.trial_world is not self._main:
                self.trial_world.close()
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

    def trial(self, instance: int, T_world_tcp: np.ndarray, width_m: float | None = None) -> tuple[int, int]:
        """One orientation of object ``instance`` with the open hand's TCP at ``T_world_tcp`` (4, 4)
        in the active world (``grasp_trial.run_trial``: approach, close, lift, hold, judge), the
        grip force set for a grasp of ``width_m`` (default: the widest opening); returns
        (outcome code, physics steps taken)."""
        return run_trial(self.trial_world, self.bodies[instance], T_world_tcp, self._lift_path_collides, width_m)

    def _lift_path_collides(self, T_world_tcp: np.ndarray) -> bool:
        """Does the closed gripper's lift from the (4, 4) pose collide (fcl, the prefilter's rule 3)?"""
        return bool(closed_lift_collides(self.models, T_world_tcp[None], self.obstacles, self.cfg.lift_distance_m)[0])
