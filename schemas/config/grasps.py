"""Configuration of antipodal grasp sampling (SPEC §2). Owned by the grasp-sampling stage."""

from pydantic import Field

from .base import Section


class RobustnessNoise(Section):
    """Dex-Net style perturbations for the robust force-closure metric eps_FC."""

    samples: int = Field(25, ge=1)
    grasp_translation_sigma_m: float = 0.002
    grasp_rotation_sigma_rad: float = 0.01
    object_translation_sigma_m: float = 0.002
    object_rotation_sigma_rad: float = 0.01
    friction_mean: float = 0.4
    friction_sigma: float = 0.1


class GraspSamplingConfig(Section):
    target_count: int = Field(400, ge=1)
    max_attempts: int = Field(4000, ge=1, description="Contact points tried before giving up.")
    axes_per_contact: int = Field(6, ge=1, description="k candidate closing axes in the friction cone.")
    sampling_friction: float = Field(0.5, gt=0.0, description="mu of the sampling friction cone.")
    orientations: int = Field(12, ge=1, le=16, description="omega = 0, 360/n, ... degrees.")
    robustness: RobustnessNoise = RobustnessNoise()
    fc_threshold: float = Field(0.5, ge=0.0, le=1.0, description="delta_FC of the static label (eq. 4.2).")
