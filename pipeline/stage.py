"""What a stage is: a pure-ish function of (config, inputs, unit key, seeded RNG).

A stage module defines one ``Stage`` and registers it in ``stages/__init__.py``.
The engine decides what runs, where and when it is done; the stage only computes
and writes into the private directory ``ctx.out_dir`` it is handed. It must not
write anywhere else (except the content-addressed cache ``ctx.cache_dir``).

Error contract:
- raise ``UnitRejected(reason)`` for bad input (broken mesh, wrong units, ...):
  deterministic, not retried, recorded in the failures table with the reason;
- any other exception is retried (bounded) and then recorded as a failure.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from homegrasp.schemas.config import HomegraspConfig

    from .inputs import StageInputs


class UnitRejected(Exception):
    """Bad input: the unit cannot be produced. The message is the specific reason."""


@dataclass
class UnitContext:
    """Everything a unit run may use. ``rng`` is its only source of randomness."""

    config: "HomegraspConfig"
    stage: str
    key: str
    rng: np.random.Generator
    seed_entropy: tuple[int, ...]
    out_dir: Path
    inputs: "StageInputs"
    cache_dir: Path
    counters: dict[str, float] = field(default_factory=dict)

    def count(self, name: str, value: float = 1) -> None:
        """Add to a counter reported in the done record and the run log (e.g. decompositions)."""
        self.counters[name] = self.counters.get(name, 0) + value

    def child_rng(self, *words: int | str) -> np.random.Generator:
        """An independent generator for a sub-part of the unit (e.g. one scene of a batch)."""
        from .seeding import derive_entropy

        return np.random.Generator(np.random.PCG64(np.random.SeedSequence(derive_entropy(self.seed_entropy, *words))))


@dataclass(frozen=True)
class Stage:
    """A pipeline stage.

    name:            dotted name, also the directory of its outputs under the root.
    inputs:          names of upstream stages whose committed outputs it reads.
    config_sections: dotted config paths that change its outputs (fingerprinted).
    version:         bump when the algorithm changes its outputs.
    list_units:      (config) -> ordered unit keys ([A-Za-z0-9._-]+) to produce.
    run_unit:        (ctx) -> None; writes the unit's outputs into ctx.out_dir.
    unit_inputs:     optional (config, key) -> {input stage: [keys]} when a unit reads only some
                     upstream units (e.g. objects.grasps/X reads objects.prepare/X); its
                     fingerprint then depends on those units only. Default: all of them.
    unit_salts:      optional (config) -> {key: text}: per-unit fingerprint material that is
                     not config (e.g. an object-set manifest's rules for that object).
    check_unit:      optional (unit_dir, checker) -> list of (path, index, message) violations
                     for ``homegrasp check`` beyond the generic digest/layout checks.
    """

    name: str
    inputs: tuple[str, ...]
    config_sections: tuple[str, ...]
    version: str
    list_units: Callable[["HomegraspConfig"], list[str]]
    run_unit: Callable[[UnitContext], None]
    unit_inputs: Callable[["HomegraspConfig", str], dict[str, list[str]]] | None = None
    unit_salts: Callable[["HomegraspConfig"], dict[str, str]] | None = None
    check_unit: Callable[[Path, Any], list[tuple[str, Any, str]]] | None = None
    description: str = ""
