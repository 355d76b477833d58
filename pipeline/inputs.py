"""Read-only access of a unit to the committed outputs of upstream stages."""

from __future__ import annotations

from pathlib import Path

from .store import Store


class StageInputs:
    """Committed (done, fingerprint-current) units of the stages a stage declared as inputs."""

    def __init__(self, store: Store, allowed: tuple[str, ...], fingerprints: dict[str, str]):
        self._store = store
        self._allowed = allowed
        self._fingerprints = fingerprints
        self._keys: dict[str, list[str]] = {}

    def _check(self, stage: str) -> None:
        if stage not in self._allowed:
            raise KeyError(f"stage {stage!r} is not a declared input (declared: {self._allowed})")

    def keys(self, stage: str) -> list[str]:
        """Sorted keys of the committed units of ``stage`` (failed units are absent)."""
        self._check(stage)
        if stage not in self._keys:
            self._keys[stage] = self._store.committed_keys(stage, self._fingerprints.get(stage))
        return self._keys[stage]

    def unit_dir(self, stage: str, key: str) -> Path:
        self._check(stage)
        if key not in self.keys(stage):
            raise KeyError(f"{stage}/{key} is not committed")
        return self._store.unit_dir(stage, key)
