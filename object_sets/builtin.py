"""The built-in object sets' names: ``blocks`` (a fixed table of cuboids and cylinders) and
``procedural-household`` (``NNN-<kind>``). Their shapes are made by
``homegrasp.stages.objects.procedural_objects``; the names are part of the set catalogue,
so resolving a set needs no stage code.
"""

from __future__ import annotations

HOUSEHOLD_KINDS: tuple[str, ...] = ("box", "can", "bottle", "cup", "mug", "bowl", "plate", "tube", "tool")

# name -> ("box", (x, y, z)) or ("cylinder", (radius, height)); metres.
BLOCKS: dict[str, tuple[str, tuple[float, ...]]] = {
    "cube-040": ("box", (0.04, 0.04, 0.04)),
    "cube-050": ("box", (0.05, 0.05, 0.05)),
    "cube-060": ("box", (0.06, 0.06, 0.06)),
    "cuboid-120x040x040": ("box", (0.12, 0.04, 0.04)),
    "cuboid-080x050x030": ("box", (0.08, 0.05, 0.03)),
    "cuboid-150x060x025": ("box", (0.15, 0.06, 0.025)),
    "cuboid-100x070x050": ("box", (0.10, 0.07, 0.05)),
    "cuboid-060x060x120": ("box", (0.06, 0.06, 0.12)),
    "cylinder-r030-h080": ("cylinder", (0.030, 0.08)),
    "cylinder-r025-h120": ("cylinder", (0.025, 0.12)),
    "cylinder-r035-h060": ("cylinder", (0.035, 0.06)),
    "cylinder-r020-h150": ("cylinder", (0.020, 0.15)),
}


def generator_names(generator: str, count: int) -> list[str]:
    """Ordered object names of a built-in generator.

    blocks: the ``BLOCKS`` table (first ``count``); procedural-household: ``NNN-<kind>``
    cycling through ``HOUSEHOLD_KINDS`` so that any prefix mixes all kinds.
    """
    if generator == "blocks":
        return list(BLOCKS)[:count]
    if generator == "procedural-household":
        return [f"{i:03d}-{HOUSEHOLD_KINDS[i % len(HOUSEHOLD_KINDS)]}" for i in range(count)]
    raise ValueError(f"unknown builtin generator {generator!r}")
