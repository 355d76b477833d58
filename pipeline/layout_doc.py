"""Renders the written, versioned description of the on-disk layout."""

from __future__ import annotations

import importlib

from homegrasp import schemas
from homegrasp.schemas.layout import GroupSpec, describe_markdown
from homegrasp.pipeline.store import __doc__ as STORE_DOC

# Layout specs of each stage's Zarr outputs: (stage, "module:ATTR").
LAYOUT_SPECS: tuple[tuple[str, str], ...] = (
    ("objects.grasps", "homegrasp.schemas.objects:GRASP_TABLE_LAYOUT"),
    ("scenes.simulate", "homegrasp.schemas.shard:SHARD_LAYOUT"),
    ("dataset.balance", "homegrasp.schemas.balance:SELECTION_LAYOUT"),
)


def layout_specs() -> list[tuple[str, GroupSpec]]:
    out = []
    for stage, ref in LAYOUT_SPECS:
        mod, attr = ref.split(":")
        try:
            out.append((stage, getattr(importlib.import_module(mod), attr)))
        except (ImportError, AttributeError):
            continue
    return out


def layout_markdown() -> str:
    parts = [f"# homegrasp on-disk layout, schema version {schemas.SCHEMA_VERSION}", "", "```", (STORE_DOC or "").strip(),
             "```", ""]
    for stage, spec in layout_specs():
        parts.append(f"## Stage `{stage}`\n")
        parts.append(describe_markdown(spec, level=3))
    return "\n".join(parts)
