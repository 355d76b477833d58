"""Configuration of grasp testing (SPEC §5, Algorithm 5.2). Owned by the grasp-testing stage."""

from pydantic import Field

from .base import Section


class GraspTestConfig(Section):
    max_grasps_per_object: int = 300
    orientations: int = 12
    pregrasp_distance_m: float = 0.05
    lift_distance_m: float = 0.05
    max_force_n: float = 5.0
    reference_mode: bool = Field(False, description="Full dynamic physics for every orientation, no prefilter.")
