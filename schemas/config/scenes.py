"""Configuration of scene simulation (SPEC §4-§6). Owned by the scenes stage."""

from typing import Literal

from pydantic import Field

from .base import Section
from .grasp_test import GraspTestConfig


class DropConfig(Section):
    min_objects: int = 1
    max_objects: int = 100
    attempts_per_object: int = 2
    scale_min: float = 0.8
    scale_max: float = 1.2
    upright_probability: float = 0.5
    drop_clearance_m: float = 0.01
    settle_time_s: float = 3.0
    rest_speed_m_s: float = 0.1
    time_step_s: float = 1.0 / 240.0
    rest_check_interval_s: float = Field(0.1, gt=0.0, description="How often settling checks whether all objects rest.")
    rest_exit_speed_m_s: float = Field(0.005, ge=0.0, description="Settling ends early once every object is slower than this (and turns slower than rest_exit_angular_rad_s) at two checks in a row.")
    rest_exit_angular_rad_s: float = Field(0.05, ge=0.0)
    penetration_tolerance_m: float = Field(0.003, gt=0.0, description="Contact distance below -this counts as interpenetrating.")
    workspace_height_tolerance_m: float = Field(0.02, gt=0.0, description="An object whose lowest point is more than this below its workspace height has left it.")
    solver_iterations: int | None = Field(None, description="pybullet solver iterations during the drop (None: pybullet default).")


class RenderConfig(Section):
    width: int = 640
    height: int = 480
    fx: float = 620.3
    fy: float = 620.7
    cx: float = 331.3
    cy: float = 235.2
    near_m: float = 0.2
    far_m: float = 2.5
    min_images: int = 10
    max_rejections: int = 25
    min_visible_pixels: int = Field(1, ge=1, description="An object counts as visible with at least this many pixels.")
    renderer: Literal["tiny", "egl"] = "tiny"


class NoiseConfig(Section):
    enabled: bool = True
    jitter_sigma_px: float = 0.5
    focal_px: float = 480.0
    baseline_m: float = 0.075
    disparity_quantum_px: float = 0.125
    window: int = 9
    dot_fraction: float = 0.11
    valid_dot_divisor: float = 1.2
    deviation_threshold: float = 0.1
    fill_radius_sq: float = 9.0
    final_constant: float = 35130.0
    final_sigma: float = 1.0 / 6.0


class ProjectionConfig(Section):
    max_deprojection_error_m: float = 0.01
    ray_overshoot_m: float = Field(0.01, ge=0.0, description="The visibility ray ends this far beyond the contact so that it reaches the object's collision hull.")


DEFAULT_DROP_REDRAWS = 3


class ScenesConfig(Section):
    scenes_per_split: dict[str, int] = Field(default_factory=lambda: {"train": 700, "val": 150, "test": 150})
    scenes_per_shard: int = Field(1, ge=1)
    drop_redraws: int = Field(DEFAULT_DROP_REDRAWS, ge=0, description=(
        "A drop that leaves no object on the furniture (every object slid off or was removed) is drawn again, "
        "on the same furniture unit, at most this many times, each with its own recorded generator; then the "
        "scene counts as failed."))
    drop: DropConfig = DropConfig()
    render: RenderConfig = RenderConfig()
    noise: NoiseConfig = NoiseConfig()
    grasp_test: GraspTestConfig = GraspTestConfig()
    projection: ProjectionConfig = ProjectionConfig()
