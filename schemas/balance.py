"""Layout and records of one ``dataset.balance`` unit (SPEC §7): a selection index plus statistics.

The unit ``<root>/dataset.balance/<name>.<split>/`` is a Zarr v3 group holding

- ``SELECTION_LAYOUT``: the kept grasp records as
  (shard, image row, grasp row) triples, sorted, no duplicates; attributes
  ``BalanceAttrs`` (view name, split, the shard keys the ``shard`` column indexes,
  per-bin statistics before and after each step);
and, next to its ``zarr.json``,

- ``balance.csv`` / ``balance.md``: the per-beta-bin table (pr and counts before/after);
- ``balance.png``: the plot (positivity rate and counts over beta, like thesis Fig. 3.5).
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from .layout import ArraySpec, GroupSpec
from .tolerances import ROUNDING_SLACK

BALANCE_SCHEMA_VERSION = "1"


class BetaBinStats(BaseModel):
    """Counts of one beta bin through the steps: psi filter -> positivity adjustment -> uniform (phi, beta)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    beta_lo_deg: float
    beta_hi_deg: float
    n_before: int
    n_pos_before: int
    n_after_psi: int
    n_pos_after_psi: int
    rate_neg: float = Field(description="Sampling rate of negatives (capped at 1).")
    rate_pos: float = Field(description="Sampling rate of positives (capped at 1).")
    n_after_positivity: int
    n_pos_after_positivity: int
    n_after: int
    n_pos_after: int


class BalanceAttrs(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    schema_version: str
    view: str
    split: str
    shard_keys: list[str] = Field(description="scenes.simulate unit keys; the `shard` column indexes this list.")
    config: dict = Field(description="The balance config section that produced this view.")
    n_records_before: int
    n_records_after: int
    beta_bins: list[BetaBinStats]
    phi_edges_deg: list[float]
    beta_edges_deg: list[float]
    cells_before: list[list[int]] = Field(description="(phi bin, beta bin) counts after the psi filter.")
    cells_after: list[list[int]] = Field(description="(phi bin, beta bin) counts of the selection.")
    cell_target: int = Field(description="Records per kept cell in step 3 (0 if step 3 is off or nothing kept).")
    notes: list[str] = []


SELECTION_LAYOUT = GroupSpec(
    name="selection",
    description="Kept grasp records of one balanced view of one split, sorted by (shard, grasp_row).",
    attrs_model="homegrasp.schemas.balance.BalanceAttrs",
    arrays=(
        ArraySpec(name="shard", dtype="int32", shape=("n_selected",), min=0,
                  description="Index into attrs.shard_keys."),
        ArraySpec(name="image_row", dtype="int64", shape=("n_selected",), min=0,
                  description="Image row within the shard's `images` group."),
        ArraySpec(name="grasp_row", dtype="int64", shape=("n_selected",), min=0,
                  description="Row within the shard's `grasps` group."),
    ),
)


def bin_edges(lo_deg: float, hi_deg: float, width_deg: float) -> np.ndarray:
    """Edges (deg) of bins of ``width_deg`` covering [lo, hi]; the last bin may be narrower."""
    n = int(np.ceil((hi_deg - lo_deg) / width_deg - ROUNDING_SLACK))
    return np.minimum(lo_deg + width_deg * np.arange(n + 1), hi_deg)
