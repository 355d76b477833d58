"""One physics trial of Algorithm 5.2 (SPEC §5) in phases: approach, close, lift, hold, judge.

``run_trial`` composes the phases; each phase is one function with its own loop bounded by
simulated time (``PhaseSteps``: steps = ceil(seconds / time step)) and returns the outcome
it decided (or None) with the physics steps it took (``hold``: the steps only; ``judge``
steps nothing). The rules are those of
``grasp_testing``'s module docstring:

- ``approach`` (reference design only): rules 1-2 in the engine, ``pose_collides`` /
  ``approach_collides``. The fast design starts at the grasp pose: the prefilter decided
  rules 1-2 geometrically.
- ``close``: the pads close with at most the grip force; the fast design stops when the
  pads shut or stall, and pads shut on an unmoved target with a free lift path are
  ``failed_to_grasp`` at once.
- ``lift``: rule 3, ``retreat_collides``, watched every step (``RetreatWatch``).
- ``hold``: the gripper holds still at the top (decides nothing).
- ``judge``: rule 4 from the contacts after the hold.

The reference design simulates every phase in full and keeps the first rule hit; the
fast design ends a trial as soon as its outcome is known. Both start from the world's
saved start state, so a trial does not depend on the trials before it.

Frames: world z up (m); grasp poses are T_world_tcp (x closing axis, z approach) of the
open gripper (the tester moves a linkage hand's TCP to where it stands open for the grasp's
width). The pybullet calls are in ``stages.sim.gripper_sim`` (the box gripper or a hand from
its description, one interface).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from homegrasp.schemas.config.grasp_test import GraspTestConfig
from homegrasp.schemas.gripper import GripperSpec, RobotGripperSpec
from homegrasp.schemas.outcomes import Outcome
from homegrasp.stages.sim.gripper_model import GripperModel, load_gripper
from homegrasp.stages.sim.gripper_sim import GripperBody, RobotGripperBody, gripper_body
from homegrasp.stages.sim.physics import PhysicsWorld
from homegrasp.stages.sim.scene_model import SettledScene

# Simulated seconds the freshly loaded scene settles before the trials' saved state is
# taken: re-created contacts find their rest first, so every trial starts calm.
SETTLE_BEFORE_TRIALS_S = 0.05

# (4, 4) T_world_tcp -> does the closed gripper's lift from that pose collide (fcl)?
LiftPathCollides = Callable[[np.ndarray], bool]


@dataclass(frozen=True)
class PhaseSteps:
    """The sim-time bound of each phase in physics steps of the world's time step."""

    approach: int   # pregrasp_distance_m / approach_speed_m_s
    close: int      # close_time_s
    lift: int       # lift_distance_m / lift_speed_m_s
    hold: int       # hold_time_s
    stall: int      # stall_time_s (at least 1): steps both pads must be still to end the close

    @classmethod
    def of(cls, world: PhysicsWorld, cfg: GraspTestConfig) -> PhaseSteps:
        return cls(approach=world.steps_for(cfg.pregrasp_distance_m / cfg.approach_speed_m_s),
                   close=world.steps_for(cfg.close_time_s),
                   lift=world.steps_for(cfg.lift_distance_m / cfg.lift_speed_m_s),
                   hold=world.steps_for(cfg.hold_time_s),
                   stall=max(1, world.steps_for(cfg.stall_time_s)))


@dataclass
class TrialWorld:
    """One loaded world of the grasp test: floor, furniture, objects (instance -> body), the
    gripper, and the saved state every trial starts from."""

    world: PhysicsWorld
    floor: int
    furniture: int
    bodies: dict[int, int]
    gripper: GripperBody | RobotGripperBody
    start_state: int
    cfg: GraspTestConfig
    steps: PhaseSteps

    def penetrated_by(self, body: int) -> set[int]:
        """Bodies ``body`` penetrates deeper than the contact tolerance (after the last step)."""
        return self.world.calls.contacts(body).bodies_within(-self.cfg.contact_tolerance_m)

    def pad_contacts(self) -> set[tuple[int, int]]:
        """(pad link 0/1, other body) the gripper's pads touch (after the last step)."""
        return self.gripper.pad_bodies(self.world.calls.contacts(self.gripper.body), self.cfg.touch_distance_m)

    def close(self) -> None:
        if self.world.is_open:
            self.world.remove_state(self.start_state)
            self.world.close()


def load_trial_world(scene: SettledScene, gripper: GripperSpec | RobotGripperSpec | GripperModel, cfg: GraspTestConfig,
                     static: frozenset[int], T_world_obj: dict[int, np.ndarray] | None) -> TrialWorld:
    """A loaded world: floor, furniture, the scene's objects (at ``T_world_obj[instance]``, default
    their settled poses; those in ``static`` with a fixed base), the gripper; settled for
    ``SETTLE_BEFORE_TRIALS_S`` and saved as the trials' start state."""
    # Joint/constraint error reduction (not contacts): pybullet's 0.2 lets the carrying
    # constraint lag ~4 steps behind a moving target (~6 mm at 0.35 m/s); 0.9 keeps it < 0.2 mm.
    # Contact pairs solved in a sorted order: measured, without it a restored trial of a
    # compound (multi-hull) object depends on the trials run before it (another final pose,
    # and for marginal grips another label).
    hand = gripper if isinstance(gripper, GripperModel) else load_gripper(gripper)
    w = PhysicsWorld(time_step_s=cfg.time_step_s, solver_iterations=cfg.solver_iterations,
                     constraint_erp=cfg.constraint_erp, sorted_pairs=True)
    try:
        floor = w.load_floor()
        furniture = w.load_urdf(scene.furniture.urdf_path, fixed=True)
        bodies: dict[int, int] = {}
        for obj in scene.objects:
            T = obj.T_world_obj if T_world_obj is None else T_world_obj[obj.instance]
            if obj.instance in static:
                # Static at load time: switching the mass of a loaded body to 0 and back
                # leaves hidden state that changes its later grasps (measured), so never toggle.
                body = w.load_urdf(obj.urdf_path, T, scale=obj.scale, fixed=True)
                w.set_friction(body, 1.0, 0.001, 0.001)
            else:
                body = w.load_object(obj.urdf_path, T, obj.scale)
            bodies[obj.instance] = body
        hand_body = gripper_body(w, hand, cfg.gripper_friction, min(cfg.max_force_n, hand.max_force_n),
                                 cfg.constraint_max_force_n)
        w.step(w.steps_for(SETTLE_BEFORE_TRIALS_S))
        return TrialWorld(world=w, floor=floor, furniture=furniture, bodies=bodies, gripper=hand_body,
                          start_state=w.save_state(), cfg=cfg, steps=PhaseSteps.of(w, cfg))
    except Exception:
        w.close()
        raise


# -- the phases -----------------------------------------------------------------------------------
def approach(tw: TrialWorld, T_world_tcp: np.ndarray) -> tuple[int | None, int]:
    """Rules 1-2 in the engine (reference design). The open gripper at the grasp pose
    penetrating anything is ``pose_collides``; then it is held open at the pre-grasp pose
    (``pregrasp_distance_m`` back along its z) and driven along +z to the grasp pose in
    ``steps.approach`` steps, a penetration on the way being ``approach_collides``. Every
    step runs whatever happens. Returns (the first rule hit or None, steps)."""
    cfg, grip, calls = tw.cfg, tw.gripper, tw.world.calls
    gbody = grip.body
    label: int | None = None
    grip.teleport(T_world_tcp)
    calls.detect_collisions()
    if tw.penetrated_by(gbody):
        label = Outcome.POSE_COLLIDES
    z_axis = T_world_tcp[:3, 2]
    T_pre = T_world_tcp.copy()
    T_pre[:3, 3] -= cfg.pregrasp_distance_m * z_axis
    grip.teleport(T_pre)
    grip.hold_open()
    calls.detect_collisions()
    if label is None and tw.penetrated_by(gbody):
        label = Outcome.APPROACH_COLLIDES
    n = tw.steps.approach
    for s in range(1, n + 1):
        T_s = T_pre.copy()
        T_s[:3, 3] += (s / n) * cfg.pregrasp_distance_m * z_axis
        grip.drive_to(T_s)
        calls.step()
        if label is None and tw.penetrated_by(gbody):
            label = Outcome.APPROACH_COLLIDES
    return label, n


def close(tw: TrialWorld, target: int, T_world_tcp: np.ndarray,
          lift_path_collides: LiftPathCollides) -> tuple[int | None, int]:
    """Close both pads at ``close_speed_m_s`` with at most the grip force, for at most
    ``steps.close`` steps. The reference design closes for the full time. The fast design
    stops when the pads shut (opening below ``closed_opening_m``) or stall (both slower than
    ``stall_speed_m_s`` for ``steps.stall`` steps, counted from the third step); pads shut
    while the target moved less than ``moved_target_m`` and with a free lift path for the
    closed gripper (``lift_path_collides``) grasped nothing: ``failed_to_grasp``.
    Returns (that outcome or None, steps)."""
    cfg, w, grip = tw.cfg, tw.world, tw.gripper
    calls = w.calls
    p_target0 = w.pose(target)[:3, 3].copy()
    grip.close(cfg.close_speed_m_s)
    n = tw.steps.close
    if cfg.reference_mode:
        for _ in range(n):
            calls.step()
        return None, n
    open_m, closed_m, stall_v, stall_n = grip.max_opening_m, cfg.closed_opening_m, cfg.stall_speed_m_s, \
        tw.steps.stall
    stalled = 0
    step, pad_states = calls.step, grip.pad_states  # looked up once: the loop runs every physics step
    for s in range(n):
        step()
        q0, q1, v0, v1 = pad_states()
        if open_m - (q0 + q1) < closed_m:  # shut
            moved = np.linalg.norm(w.pose(target)[:3, 3] - p_target0)
            empty = moved < cfg.moved_target_m and not lift_path_collides(T_world_tcp)
            return (Outcome.FAILED_TO_GRASP if empty else None), s + 1
        stalled = stalled + 1 if (s >= 2 and abs(v0) < stall_v and abs(v1) < stall_v) else 0
        if stalled >= stall_n:
            return None, s + 1
    return None, n


class RetreatWatch:
    """Rule 3 during the lift, from the contacts when the lift begins.

    What each pad touches then is a grasp, not a retreat collision, for as long as that pad
    keeps touching it (once it has separated, e.g. lifted off the support board, meeting
    that body again is a collision). The palm holds nothing and is never excused, not even
    against a body a pad touches: the furniture is one body, and a pad on the lower board
    must not excuse the palm hitting the board above. The target may keep penetrating what
    it rested on until it has come free of everything but the gripper.
    """

    def __init__(self, tw: TrialWorld, target: int):
        calls, cfg = tw.world.calls, tw.cfg
        self._calls, self._target, self._gbody, self._grip = calls, target, tw.gripper.body, tw.gripper
        self._touch, self._deep = cfg.touch_distance_m, -cfg.contact_tolerance_m
        calls.detect_collisions()
        self._excused_pads = self._grip.pad_bodies(calls.contacts(self._gbody), self._touch) - {(0, target), (1, target)}
        self._excused_target = calls.contacts(target).bodies_within(self._touch) - {self._gbody}
        self._freed = False

    def hit(self) -> bool:
        """A retreat collision after the last step.

        The same answer as testing every rule on both bodies' full contact sets, asking less
        where the answer is already known: with no pad excused, every gripper part deeper than
        the tolerance into a body other than the target is a hit; once the target has come
        free, any body but the gripper deeper than the tolerance into it is one. After a hit the
        lift ends (or, in the reference design, stops watching), so the target's contacts and
        whether it came free are not asked for then."""
        target, gbody, deep = self._target, self._gbody, self._deep
        contacts = self._calls.contacts(gbody)
        if self._excused_pads:
            pads, parts = self._grip.pads_and_parts(contacts, self._touch, deep)
            self._excused_pads &= pads
            if any(b != target and (part, b) not in self._excused_pads for part, b in parts):
                return True
        elif contacts.any_within(deep, other_than=target):
            return True
        on_target = self._calls.contacts(target)
        if self._freed:
            return on_target.any_within(deep, other_than=gbody)
        t_near, t_hit = on_target.bodies_within_both(self._touch, deep)
        t_near.discard(gbody)
        t_hit.discard(gbody)
        if not t_near:
            self._freed = True
        return bool((t_hit - self._excused_target) or (self._freed and t_hit))


def lift(tw: TrialWorld, target: int, T_world_tcp: np.ndarray, watch: bool) -> tuple[int | None, int]:
    """Lift the closed gripper ``lift_distance_m`` straight up in ``steps.lift`` steps. While
    ``watch``, every step checks rule 3 (``RetreatWatch``): the fast design ends the lift at
    the first ``retreat_collides``, the reference design lifts to the end and keeps it.
    Returns (``retreat_collides`` or None, steps)."""
    cfg, grip, calls = tw.cfg, tw.gripper, tw.world.calls
    rule = RetreatWatch(tw, target)
    n = tw.steps.lift
    x, y, z0 = (float(v) for v in T_world_tcp[:3, 3])
    quat = grip.drive_quaternion(T_world_tcp)
    label: int | None = None
    drive, step, lift_m = grip.drive_position, calls.step, cfg.lift_distance_m  # looked up once per lift
    for s in range(1, n + 1):
        # The same numbers as T_s = T_world_tcp with T_s[2, 3] += (s / n) * lift.
        drive([x, y, z0 + (s / n) * lift_m], quat)
        step()
        if watch and rule.hit():
            if not cfg.reference_mode:
                return Outcome.RETREAT_COLLIDES, s
            label, watch = Outcome.RETREAT_COLLIDES, False
    return label, n


def hold(tw: TrialWorld) -> int:
    """Hold the gripper still at the top for ``steps.hold`` steps; it decides nothing (the
    judge reads the contacts after it). Returns the steps."""
    step = tw.world.calls.step
    for _ in range(tw.steps.hold):
        step()
    return tw.steps.hold


def judge(tw: TrialWorld, target: int, z_lift_start: float) -> int:
    """Rule 4 after the hold: the gripper touching furniture or the floor is
    ``grasped_furniture``; the target touching only the gripper and risen by at least
    ``success_min_rise_m`` since the lift began (``z_lift_start``, world z of its frame, m) is
    ``success``; the gripper touching another object is ``grasped_other_object``; otherwise
    ``failed_to_grasp``."""
    calls, gbody, touch = tw.world.calls, tw.gripper.body, tw.cfg.touch_distance_m
    held = calls.contacts(gbody).bodies_within(touch)
    if tw.floor in held or tw.furniture in held:
        return Outcome.GRASPED_FURNITURE
    target_touch = calls.contacts(target).bodies_within(touch)
    rise = tw.world.pose(target)[2, 3] - z_lift_start
    if gbody in target_touch and not (target_touch - {gbody}) and rise >= tw.cfg.success_min_rise_m:
        return Outcome.SUCCESS
    if held - {target}:
        return Outcome.GRASPED_OTHER_OBJECT
    return Outcome.FAILED_TO_GRASP


def run_trial(tw: TrialWorld, target: int, T_world_tcp: np.ndarray,
              lift_path_collides: LiftPathCollides, width_m: float | None = None) -> tuple[int, int]:
    """One orientation on body ``target`` with the open gripper's TCP at ``T_world_tcp`` (4, 4),
    from the world's start state, the grip force set for a grasp of ``width_m`` (m; default the
    widest opening: it matters only for a hand whose linkage changes the force it transmits);
    returns (outcome code, physics steps taken)."""
    tw.world.restore_state(tw.start_state)
    tw.gripper.grip_for(width_m)
    reference = tw.cfg.reference_mode
    if reference:
        label, steps = approach(tw, T_world_tcp)
    else:
        tw.gripper.teleport(T_world_tcp)
        label, steps = None, 0
    empty, n = close(tw, target, T_world_tcp, lift_path_collides)
    steps += n
    if empty is not None:
        return empty, steps
    z_lift_start = tw.world.pose(target)[2, 3]
    retreat, n = lift(tw, target, T_world_tcp, watch=label is None)
    steps += n
    if retreat is not None and not reference:
        return retreat, steps
    steps += hold(tw)
    label = retreat if label is None else label
    return (judge(tw, target, z_lift_start) if label is None else label), steps
