"""Renders the written, versioned description of the on-disk layout: the store's
bookkeeping and every Zarr group the registered stages declare (``Stage.layouts``)."""

from __future__ import annotations

from collections.abc import Iterator

from homegrasp import schemas
from homegrasp.pipeline.store import __doc__ as STORE_DOC
from homegrasp.schemas.layout import GroupSpec, describe_markdown

from .stage import StageRegistry


def layout_specs(registry: StageRegistry) -> Iterator[tuple[str, GroupSpec]]:
    """(stage name, layout) of every declared Zarr group, in pipeline order."""
    for name, st in registry.items():
        for lay in st.layouts:
            yield name, lay.spec


def layout_markdown(registry: StageRegistry) -> str:
    parts = [f"# homegrasp on-disk layout, schema version {schemas.SCHEMA_VERSION}", "", "```", (STORE_DOC or "").strip(),
             "```", ""]
    for stage, spec in layout_specs(registry):
        parts.append(f"## Stage `{stage}`\n")
        parts.append(describe_markdown(spec, level=3))
    return "\n".join(parts)
