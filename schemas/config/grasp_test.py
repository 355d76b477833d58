"""Configuration of grasp testing (SPEC §5, Algorithm 5.2). Owned by the grasp-testing stage.

Every trial phase is bounded by simulated time; step counts are derived from
``time_step_s`` (never a bare step count). The label rules these fields feed are
documented in ``stages/scenes/grasp_testing.py``; the fast design and ``reference_mode``
share all of them, so a label means the same thing in both modes.
"""

from pydantic import Field

from .base import Section


class GraspTestConfig(Section):
    max_grasps_per_object: int = 300
    orientations: int = 12
    pregrasp_distance_m: float = 0.05
    lift_distance_m: float = 0.05
    max_force_n: float = 5.0
    reference_mode: bool = Field(False, description="Full dynamic physics for every orientation, no prefilter.")

    # Physics world of a trial.
    time_step_s: float = Field(1.0 / 240.0, gt=0.0)
    solver_iterations: int = Field(50, ge=1, description="Same in both modes: it changes the physics, not the work.")
    gripper_friction: float = Field(1.0, ge=0.0, description="Lateral friction of the finger pads and palm.")
    constraint_max_force_n: float = Field(500.0, gt=0.0, description="Force of the fixed constraint carrying the gripper.")
    constraint_erp: float = Field(
        0.9, gt=0.0, le=1.0,
        description="pybullet's non-contact error reduction (joints, constraints); the default 0.2 lets "
                    "the carrying constraint lag ~4 steps behind its moving target.")

    # Trial phases (simulated seconds / speeds).
    approach_speed_m_s: float = Field(0.25, gt=0.0)
    close_speed_m_s: float = Field(0.1, gt=0.0, description="Finger velocity-motor target speed while closing.")
    close_time_s: float = Field(0.5, gt=0.0, description="Upper bound of the closing phase.")
    lift_speed_m_s: float = Field(0.25, gt=0.0)
    hold_time_s: float = Field(0.1, ge=0.0, description="Hold after the lift before judging the grasp.")

    # Contact and success thresholds.
    contact_tolerance_m: float = Field(
        2e-5, ge=0.0,
        description="A contact is a collision when the bodies penetrate deeper than this (it only "
                    "ignores exact touching); the fcl prefilter uses the same threshold.")
    touch_distance_m: float = Field(
        0.001, ge=0.0, description="Bodies closer than this count as touching (holding, resting, support).")
    mesh_collision_margin_m: float = Field(
        0.001, ge=0.0,
        description="pybullet's collision margin on mesh hulls (its URDF importer's default; box "
                    "primitives are exact). The prefilter grows the gripper by it against mesh objects.")
    stall_speed_m_s: float = Field(0.002, gt=0.0, description="Fingers slower than this count as blocked.")
    box_collision_margin_m: float = Field(
        0.001, ge=0.0,
        description="pybullet's margin of box primitives: against meshes and the floor plane a box is its "
                    "core (half extents minus this) rounded by this radius; box against box is exact (measured).")
    stall_time_s: float = Field(
        0.05, gt=0.0,
        description="Fast mode ends the closing phase once both pads have been blocked this long (the "
                    "reference closes for the full close_time_s); shorter settles marginal grips less.")
    closed_opening_m: float = Field(0.001, ge=0.0, description="Opening below which the jaws count as fully closed.")
    success_min_rise_m: float = Field(
        0.025, gt=0.0, description="The target must end at least this much higher than before the lift.")
    moved_target_m: float = Field(
        0.005, gt=0.0,
        description="Fast mode ends a trial with empty shut jaws early only if the target moved less "
                    "than this while closing (otherwise the lift is simulated).")
