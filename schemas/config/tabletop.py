"""Configuration of the tabletop datasets (SPEC §9, thesis §3.3 VG-dset and §4.3 GP-net).

With ``tabletop`` set, the ``scenes.simulate`` stage builds tabletop scenes instead of
domestic ones (``stages/tabletop/tabletop_scenes.py``): one object of the split in each of
its stable poses on the plane z = 0, the workspace origin at the object's centre of mass
projected onto the plane, cameras on a sphere about that origin, static grasp labels.
Owned by the tabletop stage family.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from .base import Section


class FerrariCannyConfig(Section):
    """The robust Ferrari–Canny quality ε_Q (``stages/objects/force_closure.robust_ferrari_canny``).

    Primitive wrenches per contact: ``cone_edges`` unit-normal-force edges of the friction
    cone of the copy's μ (the ``grasps.robustness`` noise model draws μ per copy), plus the
    soft-finger torsional moments ±μ·``torsion_radius_m`` about the normal; torques are
    divided by ``torque_scale_m`` (1 m: wrenches in N and N·m about the centre of mass).
    ε_Q is the mean L1 Ferrari–Canny radius over the perturbed copies.
    """

    cone_edges: int = Field(8, ge=3, description="Edges of the linearised friction cone (Dex-Net: 8).")
    torsion_radius_m: float = Field(0.01, ge=0.0, description="Soft-finger torsion radius (0: hard point contacts).")
    torque_scale_m: float = Field(1.0, gt=0.0, description="Torques are divided by this length (m).")
    threshold: float = Field(0.002, ge=0.0, description="delta_Q of the VG-dset static label (thesis §3.3.1).")


class CameraSphereConfig(Section):
    """Camera on a sphere about the workspace origin (thesis §3.3.1): d, θ, φ each uniform.
    φ is the inclination from the plane normal (0 = straight down), θ the azimuth about +z.
    The camera looks at the origin with its x-axis parallel to the plane (upright images)."""

    distance_m: tuple[float, float] = (0.4, 1.1)
    azimuth_deg: tuple[float, float] = (0.0, 360.0)
    inclination_deg: tuple[float, float] = (0.0, 70.0)
    min_inclination_deg: float = Field(
        0.1, ge=0.0, description="phi below this is redrawn: a camera straight above the origin has no "
                                 "defined upright x-axis (conventions.look_at raises DegenerateView).")

    @model_validator(mode="after")
    def _ranges(self) -> CameraSphereConfig:
        for label, (lo, hi) in (("distance_m", self.distance_m), ("azimuth_deg", self.azimuth_deg),
                                ("inclination_deg", self.inclination_deg)):
            if not lo <= hi:
                raise ValueError(f"{label} must satisfy lo <= hi, got {(lo, hi)}")
        if self.distance_m[0] <= 0 or not 0.0 <= self.inclination_deg[0] <= self.inclination_deg[1] < 90.0:
            raise ValueError("distance must be > 0 and inclination within [0, 90) deg")
        return self


class TabletopConfig(Section):
    """One tabletop dataset variant.

    label = "gpnet" (thesis §4.3, eq. 4.2): ϱ = 1 iff ε_FC >= ``grasps.fc_threshold`` and the
      open gripper is collision-free (object + plane) at the stored orientation; the stored
      orientation is the median of the circular run of collision-free orientations among the
      ``grasps.orientations`` hinge rotations (with several runs: the run median whose
      approach is best aligned with the camera principal ray, per image); per pixel the
      highest ε_FC among collision-free grasps wins.
    label = "vgdset" (thesis §3.3.1, Alg. 3.1): per camera pose each grasp gets a random
      ω ~ U[0, 2π) about its x-axis, a grasp approaching from below (β > 90°) is rotated
      by a further 180°; ϱ = 1 iff ε_Q >= ``ferrari_canny.threshold`` and the linear approach
      (``approach_distance_m`` along +z to the pose) of the open gripper is collision-free.
    """

    label: Literal["gpnet", "vgdset"] = "gpnet"
    images_per_pose: int = Field(20, ge=1, description="Images per stable pose (GP-net 20, VG-dset 100).")
    max_stable_poses: int = Field(25, ge=1, description="Use at most this many of the object's stable poses.")
    min_pose_probability: float = Field(0.01, ge=0.0, le=1.0)
    max_grasps_per_object: int = Field(100, ge=1, description="Grasps of the object's table used (the first rows).")
    images_per_unit: int = Field(
        100, ge=1, description="Images per scenes.simulate unit at most (its disk and memory bound): a unit holds "
                               "max(1, images_per_unit // images_per_pose) stable poses of one object, or, when a "
                               "pose has more images, one batch of images_per_unit images of one pose.")
    camera: CameraSphereConfig = CameraSphereConfig()
    ferrari_canny: FerrariCannyConfig = FerrariCannyConfig()
    approach_distance_m: float = Field(0.05, ge=0.0, description="Pre-grasp distance of the linear approach (VG-dset).")
