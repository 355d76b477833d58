"""The parallel-jaw gripper described as data (SPEC §1).

Frames: every box is given in the TCP (grasp) frame -- origin at the tool centre
point between the finger pads, **x** the closing axis (first jaw contact to the
second), **z** the approach direction, y = z × x. Lengths in metres.

The palm sits ``tcp_offset_m`` behind the TCP (at z = -tcp_offset_m); finger pads
are boxes centred on x = ±(opening/2 + thickness/2), spanning z from
``pad_z_min`` to ``pad_z_max``.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator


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
