"""The order in which a stage's units are dispatched: largest first, for the makespan.

With k workers and units of very different cost (a shelf scene of 700 images next to a
side table of 20), the order units arrive in sets the makespan: a large unit dispatched
last leaves every other worker idle while it runs. Dispatching the largest first (LPT,
longest processing time first) bounds the makespan by 4/3 of the optimum.

A unit's cost comes from, in this order:

1. its recorded cost: ``duration_s`` of its done record from an earlier run (of any
   fingerprint: a re-run after a configuration change costs about what the last run did);
2. the stage's estimate (``Stage.unit_cost``: e.g. expected objects × images of its
   scenes), scaled to seconds by the units that have both (so the two kinds compare);
3. neither: the mean recorded cost when some units have one, else the listing order.

Ties keep the listing order (a stable sort), so the order is deterministic. Scheduling
only reorders dispatch: every unit computes the same bytes whatever runs before it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from homegrasp.schemas.config import HomegraspConfig

from .inputs import StageInputs
from .stage import Stage, UnitRejected


@dataclass(frozen=True)
class Schedule:
    """The dispatch order of a stage's units: ``keys`` (largest first), their ``costs``
    (seconds when ``basis`` involves records, else the estimate's own units) and ``basis``:
    "recorded", "estimate", "estimate+recorded" or "listing" (no cost known)."""

    keys: list[str]
    costs: dict[str, float]
    basis: str

    def head(self, n: int = 32) -> list[list]:
        """The first ``n`` units as [key, cost] pairs (for the run log)."""
        return [[k, round(self.costs[k], 4)] for k in self.keys[:n] if k in self.costs]


def estimate_costs(stage: Stage, config: HomegraspConfig, keys: Sequence[str], inputs: StageInputs) -> dict[str, float]:
    """The stage's own estimate of each unit's cost (``Stage.unit_cost``); {} without one. A
    unit the estimate rejects (``UnitRejected``: it will be rejected when it runs) costs 0."""
    if stage.unit_cost is None:
        return {}
    out: dict[str, float] = {}
    for k in keys:
        try:
            out[k] = float(stage.unit_cost(config, k, inputs))
        except UnitRejected:
            out[k] = 0.0
    return out


def largest_first(keys: Sequence[str], estimated: Mapping[str, float], recorded: Mapping[str, float]) -> Schedule:
    """The dispatch order of ``keys`` from the ``estimated`` and ``recorded`` costs (module
    docstring); keys missing from both mappings get the fallback of rule 3."""
    known = [k for k in keys if k in recorded]
    costs: dict[str, float] = {k: float(recorded[k]) for k in known}
    rest = [k for k in keys if k not in recorded]
    basis = "recorded" if known else "listing"
    if rest and any(k in estimated for k in rest):
        both = [k for k in known if k in estimated]
        est_sum = sum(estimated[k] for k in both)
        scale = sum(recorded[k] for k in both) / est_sum if both and est_sum > 0 else 1.0
        costs.update({k: float(estimated[k]) * scale for k in rest if k in estimated})
        basis = "estimate+recorded" if known else "estimate"
    unknown = [k for k in keys if k not in costs]
    if unknown and costs:
        mean = sum(costs.values()) / len(costs)
        costs.update({k: mean for k in unknown})
    if not costs:
        return Schedule(keys=list(keys), costs={}, basis="listing")
    return Schedule(keys=sorted(keys, key=lambda k: -costs[k]), costs=costs, basis=basis)


def makespan(costs_in_order: Sequence[float], workers: int) -> float:
    """The makespan of dispatching units of these costs in this order to ``workers`` workers,
    each unit to the first worker that is free (what the executors do)."""
    free = [0.0] * max(workers, 1)
    for c in costs_in_order:
        i = min(range(len(free)), key=free.__getitem__)
        free[i] += c
    return max(free)
