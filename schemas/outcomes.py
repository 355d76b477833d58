"""Grasp-test outcome codes (SPEC §5), one per tested orientation."""

from enum import IntEnum


class Outcome(IntEnum):
    SUCCESS = 0
    POSE_COLLIDES = 1
    APPROACH_COLLIDES = 2
    RETREAT_COLLIDES = 3
    FAILED_TO_GRASP = 4
    GRASPED_FURNITURE = 5
    GRASPED_OTHER_OBJECT = 6
    TOO_WIDE = 7  # scaled width exceeds the maximum opening: failure without physics


OUTCOME_NAMES: dict[int, str] = {int(o): o.name.lower() for o in Outcome}


# Fixed segmentation values: 0 nothing, 1 floor, 2 furniture (incl. walls), 3 + i object instance i.
SEG_EMPTY = 0
SEG_FLOOR = 1
SEG_FURNITURE = 2
SEG_FIRST_OBJECT = 3
