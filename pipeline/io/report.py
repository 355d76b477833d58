"""Ingestion reports: what went into a dataset root and why anything did not.

``object_report(root)`` and ``furniture_report(root)`` read the committed units and the
failure records of ``objects.prepare`` / ``objects.grasps`` and ``furniture.annotate``
and return one row (a flat dict of str/float/int) per input of the root's configuration:

- ``outcome``: ``prepared``, ``repaired`` (the record's notes say the mesh was changed
  to make a valid solid), ``rejected`` (bad input), ``failed`` (an error in our code or
  the machine) or ``pending`` (not run yet);
- ``detail``: the rejection/failure reason, or the repairs and notes;
- objects: scale, extents, hull count and decomposition, hull deviation (p99, max, share > 2 mm), mass, grasps found;
- furniture: units and scale applied, extents, workspace count and heights, lambda_o.

``write_report(rows, path)`` writes ``.csv`` or ``.json``; ``format_table(rows, cols)``
is the terminal table. Read-only: nothing under the root is written.
"""

from __future__ import annotations

import csv
import json
import re
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np
import zarr

from homegrasp.pipeline.io.furniture import read_annotation
from homegrasp.pipeline.io.objects import read_grasps, read_object
from homegrasp.pipeline.store import Store, open_store
from homegrasp.schemas.config import HomegraspConfig
from homegrasp.schemas.objects import is_repair_note

__all__ = ["OBJECT_COLUMNS", "FURNITURE_COLUMNS", "object_report", "furniture_report", "repair_notes",
           "write_report", "format_table", "show_report"]

OBJECT_COLUMNS = ("id", "outcome", "detail", "scale", "extents_mm", "volume_cm3", "mass_kg", "n_hulls",
                  "decomposition", "hull_p99_mm", "hull_max_mm", "hull_above_2mm", "grasps")
FURNITURE_COLUMNS = ("id", "outcome", "detail", "category", "units", "extents_m", "n_workspaces",
                     "workspace_heights_m", "lambda_o")
PREPARE, GRASPS, FURNITURE = "objects.prepare", "objects.grasps", "furniture.annotate"


def _first_line(text: str) -> str:
    return text.splitlines()[0] if text else ""


def _config(root: Path):

    attrs = dict(zarr.open_group(str(root), mode="r", zarr_format=3).attrs)
    return HomegraspConfig.model_validate(attrs["config"])


def _outcomes(root: Path, stage: str) -> tuple[set[str], dict]:
    store = open_store(root)
    done = set(store.committed_keys(stage))
    fails = {k: f for k, f in store.failures(stage).items() if k not in done}
    return done, fails


def _rows(root: Path, registry: Mapping, stage: str, columns: tuple[str, ...],
          fill: Callable[[dict, Store, str], None]) -> list[dict]:
    """One row per unit ``stage`` lists for the root's configuration (and per committed or
    failed unit beyond them): ``fill(row, store, key)`` for committed units, else the
    failure outcome or ``pending``."""
    root = Path(root)
    store = open_store(root)
    keys = registry.stage(stage).list_units(_config(root))
    done, fails = _outcomes(root, stage)
    rows = []
    for key in sorted(set(keys) | done | set(fails)):
        row = dict.fromkeys(columns, "")
        row["id"] = key
        if key in done:
            fill(row, store, key)
        elif key in fails:
            row["outcome"], row["detail"] = _failure_outcome(fails[key])
        else:
            row["outcome"] = "pending"
        rows.append(row)
    return rows


def _failure_outcome(rec) -> tuple[str, str]:
    return ("rejected" if rec.kind == "rejected" else "failed",
            _first_line(rec.message) if rec.kind == "rejected" else f"{rec.exception_type}: {_first_line(rec.message)}")


def _units_applied(source) -> str:
    """Units/up axis/scale applied to a mesh source: per distinct mesh setting for an SDF."""
    if not source.path.lower().endswith(".sdf"):
        return f"unit {source.unit_factor:g} m, up {source.up_axis}"
    found = []
    for note in source.notes:
        m = re.search(r"unit (\S+) m \((\w+)\), up (\S+) \((\w+)\), scale ([-\d.e ]+)", note)
        if m:
            text = f"unit {m[1]} m ({m[2]}), up {m[3]}" + ("" if m[5].split() == ["1", "1", "1"] else f", scale {m[5].strip()}")
            if text not in found:
                found.append(text)
    return " | ".join(found) if found else "SDF primitives (m)"


def repair_notes(root: str | Path) -> dict[str, list[str]]:
    """{object id: its repair notes} for the committed ``objects.prepare`` units that were repaired."""
    store = open_store(root)
    out = {}
    for key in store.committed_keys(PREPARE):
        try:
            rec = read_object(store.unit_dir(PREPARE, key))
        except (OSError, ValueError):
            continue
        notes = [n for n in rec.notes if is_repair_note(n)]
        if notes:
            out[key] = notes
    return out


def object_report(root: Path, registry: Mapping) -> list[dict]:
    """One row per object of the root's configured sets (``registry``'s ``objects.prepare``
    lists them; see module docstring)."""
    g_done, g_fails = _outcomes(Path(root), GRASPS)

    def fill(row: dict, store: Store, key: str) -> None:
        rec = read_object(store.unit_dir(PREPARE, key))
        repairs = [n for n in rec.notes if is_repair_note(n)]
        row["outcome"] = "repaired" if repairs else "prepared"
        row["detail"] = "; ".join(repairs + [n for n in rec.notes if not is_repair_note(n)])
        row.update(scale=round(rec.scale, 6), extents_mm=" x ".join(f"{1000 * e:.1f}" for e in rec.extents_m),
                   volume_cm3=round(rec.volume_m3 * 1e6, 3), mass_kg=round(rec.mass_kg, 4), n_hulls=rec.n_hulls,
                   decomposition=rec.decomposition)
        d = rec.hull_deviation
        if d is not None:  # datasets written before the measure have none
            row.update(hull_p99_mm=round(1000 * d.p99_m, 2), hull_max_mm=round(1000 * d.max_m, 2),
                       hull_above_2mm=round(d.share_above, 4))
        if key in g_done:
            row["grasps"] = len(read_grasps(store.unit_dir(GRASPS, key)))
        elif key in g_fails:
            row["grasps"] = "rejected: " + _failure_outcome(g_fails[key])[1]
        else:
            row["grasps"] = "pending"

    return _rows(root, registry, PREPARE, OBJECT_COLUMNS, fill)


def furniture_report(root: Path, registry: Mapping) -> list[dict]:
    """One row per furniture unit of the root's configuration (``registry``'s
    ``furniture.annotate`` lists them; see module docstring)."""

    def fill(row: dict, store: Store, key: str) -> None:
        ann = read_annotation(store.unit_dir(FURNITURE, key))
        fp = np.asarray(ann.footprint, dtype=np.float64)
        ext = np.ptp(fp, axis=0) if len(fp) else np.zeros(2)
        row.update(outcome="prepared", category=ann.category, n_workspaces=len(ann.workspaces),
                   extents_m=f"{ext[0]:.2f} x {ext[1]:.2f} x {ann.height:.2f}",
                   workspace_heights_m=" ".join(f"{h:.2f}" for h in sorted(w.height for w in ann.workspaces)),
                   lambda_o=round(ann.lambda_o, 3))
        if ann.source.kind == "mesh":
            row["units"] = _units_applied(ann.source)
            row["detail"] = "; ".join(ann.source.notes)
        else:
            row["units"] = "procedural"
            row["detail"] = ann.source.generator

    return _rows(root, registry, FURNITURE, FURNITURE_COLUMNS, fill)


def show_report(rows: list[dict], columns: tuple[str, ...], max_width: int = 60, output: Path | None = None) -> str:
    """The terminal table of ``rows`` (``format_table``); with ``output``, the rows are also
    written there (``write_report``) and a last line says so. What ``homegrasp objects
    report`` / ``homegrasp furniture report`` print."""
    text = format_table(rows, columns, max_width)
    if output is not None:
        write_report(rows, output)
        text += f"\nwrote {output}"
    return text


def write_report(rows: list[dict], path: Path) -> Path:
    """Write rows as CSV (``.csv``) or JSON (anything else: a list of objects)."""
    path = Path(path)
    if path.suffix.lower() == ".csv":
        with open(path, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]) if rows else [])
            w.writeheader()
            w.writerows(rows)
    else:
        path.write_text(json.dumps(rows, indent=1, sort_keys=False) + "\n")
    return path


def format_table(rows: list[dict], columns: tuple[str, ...], max_width: int = 60) -> str:
    """A plain-text table (columns cut to ``max_width`` characters) plus a count per outcome."""
    cells = [[str(r.get(c, "")) for c in columns] for r in rows]
    cells = [[v if len(v) <= max_width else v[: max_width - 1] + "…" for v in row] for row in cells]
    widths = [max([len(c)] + [len(row[i]) for row in cells]) for i, c in enumerate(columns)]
    line = lambda vals: "  ".join(v.ljust(w) for v, w in zip(vals, widths)).rstrip()  # noqa: E731
    out = [line(list(columns)), line(["-" * w for w in widths])] + [line(row) for row in cells]
    counts: dict[str, int] = {}
    for r in rows:
        counts[r["outcome"]] = counts.get(r["outcome"], 0) + 1
    out.append("")
    out.append(f"{len(rows)} inputs: " + ", ".join(f"{n} {k}" for k, n in sorted(counts.items())))
    return "\n".join(out)
