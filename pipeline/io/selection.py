"""The ``selection.json`` of an ``objects.select`` unit (``schemas.selection.ObjectSelection``)."""

from __future__ import annotations

import json
from pathlib import Path

from homegrasp.pipeline.io.objects import read_object
from homegrasp.pipeline.io.zarr_groups import read_group
from homegrasp.pipeline.store import open_store
from homegrasp.schemas.objects import GraspSummary
from homegrasp.schemas.selection import ObjectSelection, SelectionCandidate

SELECTION_FILE = "selection.json"
SELECT_STAGE, SELECT_UNIT = "objects.select", "selection"


def write_selection(unit_dir: Path, selection: ObjectSelection) -> Path:
    """Write ``selection.json`` (sorted keys) into ``unit_dir``."""
    path = Path(unit_dir) / SELECTION_FILE
    path.write_text(json.dumps(selection.model_dump(mode="json"), sort_keys=True, indent=1) + "\n")
    return path


def read_selection(unit_dir: Path) -> ObjectSelection:
    """The ``ObjectSelection`` of an ``objects.select`` unit directory."""
    return ObjectSelection.model_validate_json((Path(unit_dir) / SELECTION_FILE).read_text())


def object_candidates(prepared: dict[str, Path], grasps: dict[str, Path], tier_of: dict[str, int]
                      ) -> list[SelectionCandidate]:
    """Every prepared object (``objects.prepare`` unit dirs by key) with its shape complexity and,
    where its ``objects.grasps`` unit exists, its grasp difficulty (thesis orientation, larger =
    harder) and grasp count; ``tier_of``: set name -> fill_from tier. Sorted by id, unselected."""
    out = []
    for key in sorted(prepared):
        rec = read_object(prepared[key])
        difficulty, n = None, 0
        if key in grasps:
            summary = GraspSummary.model_validate(dict(read_group(Path(grasps[key]) / "grasps").attrs))
            difficulty, n = summary.difficulty, summary.n_grasps
        out.append(SelectionCandidate(id=rec.id, set=rec.set, category=rec.category, split=rec.split,
                                      complexity=rec.complexity, complexity_entropy=rec.complexity_entropy,
                                      difficulty=difficulty, n_grasps=n, tier=tier_of.get(rec.set), selected=False))
    return out


def root_candidates(root: str | Path) -> tuple[list[SelectionCandidate], bool]:
    """(candidates with complexity, difficulty and the ``selected`` flag, whether a selection
    exists) of a root: the committed ``objects.select`` record if there is one, else every
    committed prepared object (all unselected)."""
    store = open_store(root)
    if SELECT_UNIT in store.committed_keys(SELECT_STAGE):
        return list(read_selection(store.unit_dir(SELECT_STAGE, SELECT_UNIT)).candidates), True
    prepared = {k: store.unit_dir("objects.prepare", k) for k in store.committed_keys("objects.prepare")}
    grasps = {k: store.unit_dir("objects.grasps", k) for k in store.committed_keys("objects.grasps")}
    return object_candidates(prepared, grasps, {}), False
