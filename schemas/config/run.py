"""Run-level settings: master seed and split selection."""

from typing import Literal

from pydantic import Field

from .base import Section

Split = Literal["train", "val", "test"]
SplitSelection = Literal["train", "val", "test", "all"]
SPLITS: tuple[str, ...] = ("train", "val", "test")


class RunConfig(Section):
    seed: int = Field(0, ge=0, lt=2**63, description="Master seed; every unit's generator derives from it.")
    split: SplitSelection = Field("train", description="Which split the scene stages generate.")

    def splits(self) -> tuple[str, ...]:
        return SPLITS if self.split == "all" else (self.split,)
