"""``homegrasp furniture preview | stats | report``: previews (thesis Fig. 5.8) and set statistics
(Fig. 5.6, 5.7, 5.9) from ``stages.furniture.furniture_figures``, and the ingestion report of a
dataset root (``pipeline.io.report``).

``preview`` and ``stats`` read the committed ``furniture_annotations/`` by default, or a dataset
root's ``furniture.annotate/`` units with ``--root``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from homegrasp.pipeline.io.furniture import read_annotations
from homegrasp.pipeline.io.report import FURNITURE_COLUMNS, furniture_report, show_report
from homegrasp.registry import REGISTRY
from homegrasp.stages.furniture.furniture_figures import (
    annotation_dir,
    draw_preview,
    load_annotation,
    write_set_statistics,
)

app = typer.Typer(help="Furniture annotations: previews and statistics.")


@app.command()
def preview(uid: Annotated[str, typer.Argument(help="Unit id, e.g. shelf-003.")],
            output: Annotated[Path, typer.Option("-o", "--output", help="PNG to write.")],
            root: Annotated[Path | None, typer.Option(help="Dataset root (default: committed annotations).")] = None) -> None:
    """Top-down view (footprint, workspaces with heights, camera and look-to regions, walls) plus a side view."""
    try:
        ann = load_annotation(uid, root)
    except FileNotFoundError as exc:
        raise typer.BadParameter(str(exc)) from None
    draw_preview(ann, output)
    typer.echo(f"wrote {output}")


@app.command()
def stats(output: Annotated[Path, typer.Option("-o", "--output", help="Directory for plots and tables.")],
          root: Annotated[Path | None, typer.Option(help="Dataset root (default: committed annotations).")] = None) -> None:
    """Workspace area, workspace count, look-to volume (Fig. 5.6) and object/image densities (Fig. 5.7, 5.9)."""
    anns = read_annotations(annotation_dir(root))
    if not anns:
        raise typer.BadParameter(f"no annotations in {annotation_dir(root)}")
    for line in write_set_statistics(anns, output):
        typer.echo(line)
    typer.echo(f"wrote {output}")


@app.command()
def report(root: Annotated[Path, typer.Argument(help="Dataset root.")],
           output: Annotated[Path | None, typer.Option("-o", "--output", help="Also write the rows (.csv or .json).")] = None,
           width: Annotated[int, typer.Option(help="Cut table cells to this many characters.")] = 60) -> None:
    """Every furniture unit of the root: prepared / rejected (why), units applied, extents, workspaces and heights."""
    typer.echo(show_report(furniture_report(root, REGISTRY), FURNITURE_COLUMNS, width, output))
