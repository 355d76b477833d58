"""Configuration of balancing and sub-sampling (SPEC §7). Owned by the balancing stage."""

from pydantic import Field

from .base import Section


class BalanceConfig(Section):
    name: str = Field("default", pattern=r"^[A-Za-z0-9_.-]+$", description="Name of this balanced view.")
    drop_psi_ge_90: bool = True
    target_positivity: float = Field(0.19, gt=0.0, lt=1.0)
    beta_bin_deg: float = Field(5.0, gt=0.0)
    phi_bin_deg: float = Field(10.0, gt=0.0)
    uniform_phi_beta: bool = True
