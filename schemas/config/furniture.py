"""Configuration of furniture generation and annotation (SPEC §3). Owned by the furniture stage."""

from pydantic import Field

from .base import Section


class FurnitureConfig(Section):
    n_tables: int = Field(50, ge=0)
    n_shelves: int = Field(50, ge=0)
    manifests: tuple[str, ...] = Field((), description="Extra furniture manifests (YAML) of user meshes.")
    model_path: tuple[str, ...] = Field((), description="Folders holding Gazebo model folders for model://NAME, searched "
                                                        "after the folders around the SDF itself, before GAZEBO_MODEL_PATH / "
                                                        "GZ_SIM_RESOURCE_PATH and the manifest's folder and its parents.")
    max_height_m: float = Field(2.2, gt=0.0)
    max_footprint_m: float = Field(5.0, gt=0.0, description="Largest allowed footprint extent (catches cm meshes read as m).")
    normal_tolerance_rad: float = Field(0.02, gt=0.0)
    min_workspace_area_m2: float = Field(0.01, gt=0.0)
    min_workspace_width_m: float = Field(0.06, gt=0.0)
    min_headroom_m: float = Field(0.05, gt=0.0)
    headroom_ray_spacing_m: float = Field(0.02, gt=0.0, description="Grid spacing of the upward headroom rays.")
    min_headroom_fraction: float = Field(0.5, gt=0.0, le=1.0,
                                         description="Fraction of a region's rays that must find min_headroom_m free.")
    height_merge_tol_m: float = Field(0.002, gt=0.0, description="Upward faces closer in z than this form one level.")
    concave_hull_ratio: float = Field(0.3, ge=0.0, le=1.0, description="shapely.concave_hull ratio of the footprint.")
    camera_band_min_m: float = 0.1
    camera_band_max_m: float = 1.0
    wall_clearance_m: float = 0.3
    wall_thickness_m: float = Field(0.1, gt=0.0)
    wall_height_m: float = Field(2.5, gt=0.0)
    look_to_dilation_m: float = 0.05
    raster_cell_m: float = 0.05
    camera_height_min_m: float = 1.0
    camera_height_max_m: float = 1.55
    look_to_below_lowest_m: float = 0.05
    look_to_above_highest_m: float = 0.2
    area_per_object_m2: float = Field(0.16, gt=0.0, description="lambda_o = wa / this (eq. 5.1).")
    volume_per_image_m3: float = Field(0.01, gt=0.0, description="lambda_i = lv / this (eq. 5.2).")
    split_fractions: tuple[float, float, float] = Field((0.7, 0.15, 0.15),
                                                        description="train/val/test fractions per category.")
