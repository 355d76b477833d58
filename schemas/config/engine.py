"""Engine and store settings (none of them change any output byte)."""

from pydantic import Field

from .base import Section

DEFAULT_WORKER_CACHE_BYTES = 4 * 2**30


class EngineConfig(Section):
    max_attempts: int = Field(3, ge=1, le=20, description="Attempts per unit before it is recorded as failed.")
    lock_stale_after_s: float = Field(60.0, gt=1.0, description="A lock whose heartbeat is older is stale.")
    heartbeat_s: float = Field(5.0, gt=0.1)
    max_in_flight_per_worker: int = Field(2, ge=1, description="Units submitted at a time per worker process (local) or per CPU (Ray).")
    worker_cache_bytes: int = Field(DEFAULT_WORKER_CACHE_BYTES, ge=0, description=(
        "Byte limit of a host's local copies of input units of an object-store root (under HOMEGRASP_CACHE/units); "
        "least recently used entries not in use are evicted."))


class StoreConfig(Section):
    zstd_level: int = Field(3, ge=1, le=22, description="Zstd level of every compressed array.")
    images_per_zarr_shard: int = Field(16, ge=1, description="Images per zarr-3 shard of the image stacks.")
