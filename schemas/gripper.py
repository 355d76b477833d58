"""The parallel-jaw gripper described as data (SPEC §1).

Frames: every box is given in the TCP (grasp) frame -- origin at the tool centre
point between the finger pads, **x** the closing axis (first jaw contact to the
second), **z** the approach direction, y = z × x. Lengths in metres.

The palm sits ``tcp_offset_m`` behind the TCP (at z = -tcp_offset_m); finger pads
are boxes centred on x = ±(opening/2 + thickness/2), spanning z from
``pad_z_min`` to ``pad_z_max``.
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from .tolerances import AXIS_NORM_MIN, PERPENDICULAR_COS


class BoxSpec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    size: tuple[float, float, float] = Field(description="Full extents along x, y, z (m).")
    center: tuple[float, float, float] = Field(description="Box centre in the TCP frame (m).")


class GripperSpec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str
    max_opening_m: float = Field(gt=0.0, description="Maximum usable opening between the pads.")
    finger_thickness_m: float = Field(gt=0.0, description="Pad thickness along x.")
    finger_width_m: float = Field(gt=0.0, description="Pad width along y.")
    finger_length_m: float = Field(gt=0.0, description="Pad length along z.")
    finger_depth_m: float = Field(gt=0.0, description="How far the pads reach past the TCP-plane towards the palm (grasp depth).")
    tip_beyond_tcp_m: float = Field(ge=0.0, description="How far the finger tips reach beyond the TCP along +z.")
    tcp_offset_m: float = Field(gt=0.0, description="Distance from the palm face to the TCP along z.")
    palm_size_m: tuple[float, float, float] = Field(description="Palm box extents (x, y, z); its front face is at z = -tcp_offset_m.")
    max_force_n: float = Field(5.0, gt=0.0, description="Grip force limit.")

    @model_validator(mode="after")
    def _consistent(self) -> GripperSpec:
        if self.tip_beyond_tcp_m >= self.finger_length_m:
            raise ValueError("tip_beyond_tcp_m must be smaller than finger_length_m")
        return self

    @property
    def pad_z_max(self) -> float:
        return self.tip_beyond_tcp_m

    @property
    def pad_z_min(self) -> float:
        return self.tip_beyond_tcp_m - self.finger_length_m

    def finger_boxes(self, opening_m: float | None = None) -> tuple[BoxSpec, BoxSpec]:
        """The two pads at ``opening_m`` (default: fully open), in the TCP frame."""
        w = self.max_opening_m if opening_m is None else opening_m
        zc = 0.5 * (self.pad_z_max + self.pad_z_min)
        xc = 0.5 * w + 0.5 * self.finger_thickness_m
        size = (self.finger_thickness_m, self.finger_width_m, self.finger_length_m)
        return (BoxSpec(size=size, center=(-xc, 0.0, zc)), BoxSpec(size=size, center=(xc, 0.0, zc)))

    def palm_box(self) -> BoxSpec:
        sx, sy, sz = self.palm_size_m
        return BoxSpec(size=(sx, sy, sz), center=(0.0, 0.0, -self.tcp_offset_m - 0.5 * sz))

    def boxes(self, opening_m: float | None = None) -> tuple[BoxSpec, BoxSpec, BoxSpec]:
        """(palm, finger_1, finger_2) in the TCP frame."""
        return (self.palm_box(), *self.finger_boxes(opening_m))


GRIPPER_PRESETS: dict[str, GripperSpec] = {
    # PAL gripper on TIAGo: pads 0.01 x 0.05 x 0.11 m, 0.08 m opening, grasp frame
    # 0.12 m in front of the palm link. Pads reach 0.01 m past the TCP.
    "pal": GripperSpec(name="pal", max_opening_m=0.08, finger_thickness_m=0.01, finger_width_m=0.05,
                       finger_length_m=0.11, finger_depth_m=0.10, tip_beyond_tcp_m=0.01,
                       tcp_offset_m=0.12, palm_size_m=(0.11, 0.06, 0.04)),
    # Franka hand: 0.08 m opening, fingers ~0.054 m, TCP ~0.1034 m from the hand flange;
    # the palm face is at the finger roots, ~0.05 m behind the TCP.
    "franka": GripperSpec(name="franka", max_opening_m=0.08, finger_thickness_m=0.01, finger_width_m=0.02,
                          finger_length_m=0.054, finger_depth_m=0.045, tip_beyond_tcp_m=0.009,
                          tcp_offset_m=0.045, palm_size_m=(0.2, 0.06, 0.058)),
}

GripperPreset = Literal["pal", "franka"]


class RobotGripperSpec(BaseModel):
    """A parallel-jaw gripper read from its robot description (URDF or xacro).

    Frames: ``closing_axis`` and ``approach_axis`` are unit directions in the frame of
    ``base_link`` (default: the description's root link). The TCP frame has x = the
    closing axis (from the contact surface of ``pad_links[0]`` to that of ``pad_links[1]``),
    z = the approach axis, y = z x x. Its origin is, at every opening, the midpoint between
    the two pads' contact surfaces: along z at the middle of the contact patches, or
    ``tcp_from_tip_m`` behind the foremost point of the pads when that is set (the box
    presets' convention: their TCP is ``tip_beyond_tcp_m`` behind the finger tips).
    A linkage hand (Robotiq 2F-85) moves that point along z as it closes; the model
    reports the offset (``stages.sim.gripper_model.GripperModel.tcp_depth_m``).

    ``opening_joints`` are set to one common value q (the driving value); joints with
    ``<mimic>`` of any joint follow it (pybullet ignores ``<mimic>``: the model computes
    every joint from q). Lengths in metres.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str
    urdf: str = Field(description="The .urdf or .xacro file: a path, '$(find pkg)/rel' or 'package://pkg/rel'.")
    search_path: tuple[str, ...] = Field((), description="Folders holding ROS packages (for $(find pkg) and "
                                                         "package://), searched before ROS_PACKAGE_PATH.")
    xacro_args: dict[str, str] = Field(default_factory=dict, description="Values of the xacro file's <xacro:arg>s.")
    base_link: str | None = Field(None, description="The link whose frame the axes are given in (default: the root).")
    pad_links: tuple[str, str] = Field(description="The links whose collision geometry touches the object: the "
                                                   "first jaw (at -x of the TCP) and the second (at +x).")
    opening_joints: tuple[str, ...] = Field(min_length=1, description="The joints that open the jaws, all driven "
                                                                      "to the same value; mimic joints follow.")
    closing_axis: tuple[float, float, float] = Field((1.0, 0.0, 0.0), description="First pad to second, base frame.")
    approach_axis: tuple[float, float, float] = Field((0.0, 0.0, 1.0), description="Towards the object, base frame.")
    tcp_from_tip_m: float | None = Field(None, ge=0.0, description="TCP this far behind the pads' foremost point; "
                                                                   "None: the middle of the contact patches.")
    max_opening_m: float | None = Field(None, gt=0.0, description="Use the hand only up to this opening (default: "
                                                                  "the joint limits' widest opening).")
    max_force_n: float = Field(5.0, gt=0.0, description="Grip force limit at the pads.")

    @model_validator(mode="after")
    def _axes(self) -> RobotGripperSpec:
        c, a = self.closing_axis, self.approach_axis
        nc, na = math.hypot(*c), math.hypot(*a)
        if nc < AXIS_NORM_MIN or na < AXIS_NORM_MIN:
            raise ValueError("closing_axis and approach_axis must be non-zero")
        if abs(sum(x * y for x, y in zip(c, a))) / (nc * na) > PERPENDICULAR_COS:
            raise ValueError("closing_axis and approach_axis must be perpendicular")
        if self.pad_links[0] == self.pad_links[1]:
            raise ValueError("pad_links must name two different links")
        return self


# Robot-description presets: the descriptions are not part of homegrasp. search_path is
# relative to the working directory (a checkout beside ../shared); set gripper.search_path
# (or ROS_PACKAGE_PATH) to the folder that holds the packages elsewhere.
SHARED_GRIPPERS = "../shared/data/grippers"
ROBOT_GRIPPER_PRESETS: dict[str, RobotGripperSpec] = {
    # PAL gripper (TIAGo), pal_gripper_description: two independent prismatic fingers
    # (0..0.045 m each), box pads 0.01 x 0.05 x 0.11 m, TCP 0.01 m behind the tips as in
    # the `pal` box preset. Axes of the test robot's base_link (fingers along +z).
    "pal-urdf": RobotGripperSpec(
        name="pal-urdf", urdf="$(find pal_gripper_description)/robots/gripper_test.urdf.xacro",
        search_path=(SHARED_GRIPPERS,), base_link="base_link",
        pad_links=("gripper_right_finger_link", "gripper_left_finger_link"),
        opening_joints=("gripper_right_finger_joint", "gripper_left_finger_joint"),
        closing_axis=(1.0, 0.0, 0.0), approach_axis=(0.0, 0.0, 1.0), tcp_from_tip_m=0.01,
        max_opening_m=0.08),  # SPEC §1's usable opening, as the `pal` box preset (the joints open 0.09)
    # Robotiq 2F-85 (PickNik robotiq_description): one driving knuckle joint (0 open ..
    # 0.8 rad closed), five mimic joints, a four-bar linkage that keeps the tips parallel
    # while they move along the approach axis. TCP between the fingertip pads.
    "robotiq-2f85": RobotGripperSpec(
        name="robotiq-2f85", urdf="$(find robotiq_description)/urdf/robotiq_2f_85_gripper.urdf.xacro",
        search_path=(SHARED_GRIPPERS,), base_link="robotiq_85_base_link",
        pad_links=("robotiq_85_right_finger_tip_link", "robotiq_85_left_finger_tip_link"),
        opening_joints=("robotiq_85_left_knuckle_joint",),
        closing_axis=(1.0, 0.0, 0.0), approach_axis=(0.0, 0.0, 1.0),
        max_opening_m=0.085),  # the 85 mm stroke (the joint limits give 0.08499999): the loader's w_max
}


def gripper_from_config(value: object) -> GripperSpec | RobotGripperSpec:
    """The gripper a ``gripper:`` config value names: a preset name (box or robot
    description), ``{preset: NAME, field: value, ...}`` (a preset with fields replaced),
    ``{urdf: ..., ...}`` (a RobotGripperSpec) or the fields of a GripperSpec."""
    if isinstance(value, GripperSpec | RobotGripperSpec):
        return value
    allowed = sorted(GRIPPER_PRESETS) + sorted(ROBOT_GRIPPER_PRESETS)
    if isinstance(value, str):
        value = {"preset": value}
    if not isinstance(value, dict):
        raise ValueError(f"gripper: expected a preset name or a mapping, got {type(value).__name__}")
    if "preset" in value:
        name = value["preset"]
        base: GripperSpec | RobotGripperSpec | None = GRIPPER_PRESETS.get(name) or ROBOT_GRIPPER_PRESETS.get(name)
        if base is None:
            raise ValueError(f"unknown gripper preset {name!r}; allowed: {allowed}")
        rest = {k: v for k, v in value.items() if k != "preset"}
        return type(base).model_validate({**base.model_dump(), **rest}) if rest else base
    if "urdf" in value:
        return RobotGripperSpec.model_validate(value)
    return GripperSpec.model_validate(value)
