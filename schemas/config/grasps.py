"""Configuration of antipodal grasp sampling (SPEC §2). Owned by the grasp-sampling stage."""

from pydantic import Field

from .base import Section


class RobustnessNoise(Section):
    """Dex-Net style perturbations for the robust force-closure metric eps_FC.

    Exact model (``stages/force_closure.perturb_grasps``), per grasp (centre c, closing
    axis a, object frame) and per copy s = 1..samples, all draws independent:
      grasp pose:   c_g = c + t_g,  t_g ~ N(0, grasp_translation_sigma_m² I3);
                    a_g = R_g a,    R_g = exp([w_g]x), w_g ~ N(0, grasp_rotation_sigma_rad² I3)
                    (rotation about the grasp centre);
      object pose:  the object moves by (R_o, t_o) about its origin (the COM):
                    R_o = exp([w_o]x), w_o ~ N(0, object_rotation_sigma_rad² I3),
                    t_o ~ N(0, object_translation_sigma_m² I3); the grasp seen by the
                    moved object is c' = R_oᵀ (c_g − t_o), a' = R_oᵀ a_g;
      friction:     mu ~ N(friction_mean, friction_sigma²), clipped at 0.
    A copy is in force closure if the jaws closing along a' from c' ∓ (W/2) a' touch
    front faces whose contacts satisfy the two-contact friction-cone condition with mu.
    """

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
    batch_contacts: int = Field(64, ge=1, description="Contact points sampled and scored per vectorised batch.")
    contact_offset_m: float = Field(1e-4, ge=0.0, description="Rays start this far inside the surface to skip the contact's own face.")
