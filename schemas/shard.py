"""Layout of one scene shard: the output of one ``scenes.simulate`` unit (SPEC §4-§6).

A shard is a Zarr v3 group ``<root>/scenes.simulate/<unit_key>/`` holding a batch of
scenes, their images and the visible grasp records. Ragged tables are columnar with
per-row offsets (``*_offsets``, length rows + 1, first 0, last = table length).

Segmentation values: 0 = nothing, 1 = floor, 2 = furniture (and walls),
3 + i = object instance i of the image's scene (see ``schemas.outcomes``).
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field, SerializerFunctionWrapHandler, model_serializer

from .layout import ArraySpec, GroupSpec
from .outcomes import Outcome

OUTCOME_VALUES = tuple(int(o) for o in Outcome)


class Removal(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    object_id: str
    attempt: int
    reason: str = Field(description="moving | left_workspace | overhangs | interpenetrating | load_failed | ...")


# The SceneRecord.furniture_id of a tabletop scene (SPEC §9): the object stands on the plane
# z = 0, not on a furniture unit, so there is no furniture.annotate unit to resolve.
PLANE_SUPPORT_ID = "tabletop-plane"


class SceneDraw(BaseModel):
    """An earlier draw of a scene whose drop left no object on the furniture, so the scene
    was drawn again (``scenes.drop_redraws``)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    draw: int = Field(description="0: the scene's own generator; a >= 1: re-draw a.")
    seed_entropy: list[int] = Field(description="SeedSequence entropy words of that draw's generator.")
    n_objects_requested: int
    removals: list[Removal]


class OmitsEmptyRedraws(BaseModel):
    """A record with a ``redraws`` list (``SceneDraw``) that is left out of its JSON when empty, so a
    scene built by its first draw is written exactly as before re-draws existed."""

    @model_serializer(mode="wrap")
    def _without_empty_redraws(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        data = handler(self)
        if not getattr(self, "redraws", None):
            data.pop("redraws", None)
        return data


class SceneRecord(OmitsEmptyRedraws):
    """Per-scene metadata, stored in the ``scenes`` group attributes as a list."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    scene_id: str
    split: str
    furniture_id: str
    seed_entropy: list[int] = Field(description="SeedSequence entropy words of the generator of the draw that "
                                                "built this scene (the last one, see redraws).")
    object_ids: list[str] = Field(description="Object id per placed instance (instance i -> segmentation 3 + i).")
    n_objects_requested: int
    removals: list[Removal] = []
    n_images_rejected: int = 0
    notes: list[str] = []
    redraws: list[SceneDraw] = Field([], description="The earlier draws whose drop left no object, in order "
                                                     "(empty: the scene's first draw built it).")


class ShardAttrs(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    schema_version: str
    unit_key: str
    scenes: list[SceneRecord]
    image_width: int
    image_height: int
    reference_mode: bool = False


SHARD_LAYOUT = GroupSpec(
    name="shard",
    description="One scenes.simulate unit: a batch of scenes, their rendered images and visible grasps.",
    attrs_model="homegrasp.schemas.shard.ShardAttrs",
    subgroups=(
        GroupSpec(
            name="scenes",
            description="Per scene: the settled objects (ragged over instances).",
            arrays=(
                ArraySpec(name="object_offsets", dtype="int64", shape=("n_scenes+1",), kind="offsets",
                          offsets_of="n_instances", description="Instance rows of each scene."),
                ArraySpec(name="object_pose", dtype="float64", shape=("n_instances", 4, 4), unit="m", frame="world",
                          description="T_world_object of each settled instance: the frame of its meshes, hulls and grasp table "
                                      "(origin at the centre of mass; schemas.conventions)."),
                ArraySpec(name="object_scale", dtype="float64", shape=("n_instances",), min=0.5, max=2.0,
                          description="Drop-time scale s of each instance."),
            ),
        ),
        GroupSpec(
            name="images",
            description="Rendered views; image stacks are chunked one image per chunk, zarr-3 sharded.",
            arrays=(
                ArraySpec(name="depth_clean", dtype="float32", shape=("n_images", "H", "W"), unit="m", frame="camera",
                          min=0.0, max=10.0, description="Rendered depth along the optical axis; 0 = no surface."),
                ArraySpec(name="depth_noisy", dtype="float32", shape=("n_images", "H", "W"), unit="m", frame="camera",
                          min=0.0, max=10.0, description="Kinect-model noisy depth (SPEC §4); 0 = invalid."),
                ArraySpec(name="segmentation", dtype="uint16", shape=("n_images", "H", "W"),
                          description="0 nothing, 1 floor, 2 furniture, 3+i instance i of the scene."),
                ArraySpec(name="intrinsics", dtype="float64", shape=("n_images", 3, 3), unit="px",
                          description="Pinhole matrix K."),
                ArraySpec(name="T_world_cam", dtype="float64", shape=("n_images", 4, 4), unit="m", frame="world<-camera",
                          description="Camera pose, OpenCV camera frame."),
                ArraySpec(name="scene_index", dtype="int32", shape=("n_images",), min=0,
                          description="Row of the image's scene in `scenes`."),
                ArraySpec(name="grasp_offsets", dtype="int64", shape=("n_images+1",), kind="offsets",
                          offsets_of="n_grasps", description="Rows of each image's visible grasps in `grasps`."),
            ),
        ),
        GroupSpec(
            name="grasps",
            description="Visible grasp records (one per pixel after the success/Ψ rule), ragged over images.",
            arrays=(
                ArraySpec(name="uv", dtype="int32", shape=("n_grasps", 2), unit="px", min=0,
                          description="Pixel (u=column, v=row) of the visible contact."),
                ArraySpec(name="quat_cam", dtype="float32", shape=("n_grasps", 4), frame="camera",
                          kind="unit_quaternion", description="Grasp orientation R_cam_grasp, wxyz."),
                ArraySpec(name="tcp_cam", dtype="float32", shape=("n_grasps", 3), unit="m", frame="camera",
                          description="TCP position in the camera frame."),
                ArraySpec(name="width", dtype="float32", shape=("n_grasps",), unit="m", min=0.0, max=0.5,
                          description="Contact distance after drop-time scaling."),
                ArraySpec(name="success", dtype="bool", shape=("n_grasps",), kind="bool",
                          description="The stored orientation succeeded."),
                ArraySpec(name="psi", dtype="float32", shape=("n_grasps",), unit="rad", min=0.0, max=3.1416,
                          description="Angle between grasp z and the camera principal ray."),
                ArraySpec(name="beta", dtype="float32", shape=("n_grasps",), unit="rad", min=0.0, max=3.1416,
                          description="Angle between grasp z and world +z."),
                ArraySpec(name="contact_depth", dtype="float32", shape=("n_grasps",), unit="m", min=0.0,
                          description="Camera-frame z of the visible contact."),
                ArraySpec(name="eps_fc", dtype="float32", shape=("n_grasps",), min=0.0, max=1.0,
                          description="Robust force-closure metric of the grasp."),
                ArraySpec(name="instance", dtype="int32", shape=("n_grasps",), min=0,
                          description="Object instance within the image's scene."),
                ArraySpec(name="grasp_index", dtype="int32", shape=("n_grasps",), min=0,
                          description="Row in the object's objects.grasps table."),
                ArraySpec(name="run_index", dtype="int16", shape=("n_grasps",), min=0,
                          description="Which circular run of successes (0 for failures)."),
                ArraySpec(name="orientation_index", dtype="int16", shape=("n_grasps",), min=0, max=15,
                          description="omega index of the stored orientation."),
                ArraySpec(name="outcomes", dtype="uint8", shape=("n_grasps", 12), kind="enum",
                          enum_values=OUTCOME_VALUES, description="Outcome code per orientation omega_k."),
                ArraySpec(name="noisy_valid", dtype="bool", shape=("n_grasps",), kind="bool",
                          description="The noisy depth is valid at (u, v)."),
            ),
        ),
    ),
)
