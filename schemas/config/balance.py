"""Configuration of balancing and sub-sampling (SPEC §7, thesis §3.3.2). Owned by the balancing stage.

One balanced *view* of a dataset per ``name``: its units are ``<name>.<split>``, so
views with different names coexist under ``<root>/dataset.balance/``.
"""

from __future__ import annotations

from pydantic import Field, model_validator

from .base import Section


class BalanceConfig(Section):
    name: str = Field("default", pattern=r"^[A-Za-z0-9_-]+$",
                      description="Name of this balanced view (unit keys are '<name>.<split>'; no dots).")
    drop_psi_ge_90: bool = Field(True, description="Step 1: drop grasps with psi >= psi_max_deg.")
    psi_max_deg: float = Field(90.0, gt=0.0, le=180.0, description="Psi threshold of step 1 (deg).")
    adjust_positivity: bool = Field(True, description="Step 2: per-beta-bin positivity adjustment.")
    target_positivity: float = Field(0.19, gt=0.0, lt=1.0, description="pr* (Dex-Net 2.0 rate).")
    beta_bin_deg: float = Field(5.0, gt=0.0, description="Width of the beta bins (deg).")
    beta_range_deg: tuple[float, float] = Field((0.0, 180.0), description="Binned beta range (deg).")
    phi_bin_deg: float = Field(10.0, gt=0.0, description="Width of the camera-inclination bins (deg).")
    phi_range_deg: tuple[float, float] = Field((0.0, 180.0), description="Binned phi range (deg).")
    uniform_phi_beta: bool = Field(True, description="Step 3: sub-sample to uniform counts over (phi, beta) cells.")
    min_cell_records: int = Field(10, ge=1, description="Step 3 ignores (drops) cells with fewer records.")
    cell_target: int | None = Field(None, ge=1, description="Records per cell in step 3; None = the largest "
                                    "count every kept cell can supply at its positivity rate.")

    @model_validator(mode="after")
    def _ranges(self) -> BalanceConfig:
        for label, (lo, hi) in (("beta_range_deg", self.beta_range_deg), ("phi_range_deg", self.phi_range_deg)):
            if not 0.0 <= lo < hi <= 180.0:
                raise ValueError(f"{label} must satisfy 0 <= lo < hi <= 180, got {(lo, hi)}")
        return self
