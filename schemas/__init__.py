"""homegrasp schemas: the single truth for configuration, records and the on-disk layout.

Modules:
- ``config``      -- the pydantic configuration (one module per section) and presets.
- ``conventions`` -- units, frames and quaternion conventions (SPEC §0).
- ``gripper``     -- the parallel-jaw gripper described as data (SPEC §1).
- ``records``     -- engine records: done records, failure records, run log lines.
- ``layout``      -- array/group specifications used by writers, the checker and readers.
- ``objects`` / ``furniture`` / ``shard`` / ``balance`` -- per-stage record and layout specs.
"""

SCHEMA_VERSION = "1.0.0"
