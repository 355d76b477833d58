"""Read-only access of a unit to the committed outputs of its declared upstream stages.

The driver hands every unit a manifest of the upstream units that are committed
*for the current configuration* ({stage: {key: digest}}), so stale outputs of an
older configuration are never read.
"""

from __future__ import annotations

from pathlib import Path

from .store import Store


class StageInputs:
    def __init__(self, store: Store, allowed: tuple[str, ...], manifest: dict[str, dict[str, str]]):
        self._store = store
        self._allowed = allowed
        self._manifest = manifest

    def _check(self, stage: str) -> None:
        if stage not in self._allowed:
            raise KeyError(f"stage {stage!r} is not a declared input (declared: {self._allowed})")

    def keys(self, stage: str) -> list[str]:
        """Sorted keys of the committed units of ``stage`` (failed units are absent)."""
        self._check(stage)
        return sorted(self._manifest.get(stage, {}))

    def unit_dir(self, stage: str, key: str) -> Path:
        self._check(stage)
        if key not in self._manifest.get(stage, {}):
            raise KeyError(f"{stage}/{key} is not committed for this configuration")
        return self._store.unit_dir(stage, key)

    def restricted(self, stage: str, keys: set[str]) -> StageInputs:
        """The same inputs with only ``keys`` of ``stage`` committed (e.g. the objects a
        selection drew); the other stages are unchanged."""
        self._check(stage)
        manifest = dict(self._manifest)
        manifest[stage] = {k: v for k, v in self._manifest.get(stage, {}).items() if k in keys}
        return StageInputs(self._store, self._allowed, manifest)
