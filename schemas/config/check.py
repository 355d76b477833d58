"""Thresholds of ``homegrasp check --deep`` (issue 9): image–label consistency.

Not a section of the run configuration (checking never changes a dataset's
fingerprints); the CLI builds it from its options. The de-projection limit is the
dataset's own ``scenes.projection.max_deprojection_error_m``.
"""

from pydantic import Field

from .base import Section


class DeepCheckConfig(Section):
    sample_images: int = Field(20, ge=1, description="Images checked, drawn without replacement over all shards.")
    seed: int = Field(0, ge=0, description="Seed of the image sample (np.random.default_rng).")
    min_visible_pixels: int = Field(400, ge=1, description="Instances with fewer segmentation pixels are not checked.")
    min_coverage: float = Field(0.98, ge=0.0, le=1.0,
                                description="Share of an instance's segmentation pixels its rasterised visual mesh must cover.")
    depth_tolerance_m: float = Field(0.005, gt=0.0,
                                     description="|rasterised depth - depth_clean| allowed where the instance is nearest.")
    min_depth_share: float = Field(0.98, ge=0.0, le=1.0,
                                   description="Share of those pixels that must lie within depth_tolerance_m.")
    max_contact_distance_m: float = Field(0.002, gt=0.0,
                                          description="Largest distance of a grasp contact from the object's surface.")
