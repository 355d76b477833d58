"""``homegrasp objects report | stats | preview``: the ingestion report of a root's objects
(``pipeline.io.report``), the shape complexity × grasp difficulty figure and a preview of one
prepared object (``stages.objects.object_figures``).

- ``objects report ROOT [-o FILE.csv|.json]``: every object of the root's configured
  sets with its outcome (prepared / repaired (what) / rejected (why) / failed /
  pending), scale, extents, hull count, grasps found.
- ``objects stats ROOT -o fig.png``: shape complexity × grasp difficulty (thesis Fig. 5.4 a-c),
  difficulty in the thesis's orientation (larger = harder); selected objects marked when
  ``objects.select`` ran.
- ``objects preview ID --root ROOT -o x.png``: the visual mesh, the convex hulls and a
  few sampled grasps drawn as grippers, object frame.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from homegrasp.pipeline.io.report import OBJECT_COLUMNS, object_report, show_report
from homegrasp.pipeline.io.selection import root_candidates
from homegrasp.pipeline.store import open_store
from homegrasp.registry import REGISTRY
from homegrasp.stages.objects.object_figures import complexity_difficulty_png, complexity_table, draw_object_preview

from .options import root_config

app = typer.Typer(help="Objects: ingestion report and previews.", no_args_is_help=True)


@app.command()
def report(root: Annotated[Path, typer.Argument(help="Dataset root.")],
           output: Annotated[Path | None, typer.Option("-o", "--output", help="Also write the rows (.csv or .json).")] = None,
           width: Annotated[int, typer.Option(help="Cut table cells to this many characters.")] = 60) -> None:
    """Every object of the root's sets: prepared / repaired (what) / rejected (why), scale, extents, hulls, grasps."""
    typer.echo(show_report(object_report(root, REGISTRY), OBJECT_COLUMNS, width, output))


@app.command()
def stats(root: Annotated[Path, typer.Argument(help="Dataset root.")],
          output: Annotated[Path, typer.Option("-o", "--output", help="PNG of the complexity × difficulty figure.")]
          = Path("objects_stats.png"),
          selected_only: Annotated[bool, typer.Option(help="Only the objects objects.select drew.")] = False) -> None:
    """Shape complexity × grasp difficulty of the root's objects (thesis Fig. 5.4), table + PNG."""
    cands, has_selection = root_candidates(root)
    if not cands:
        raise typer.BadParameter(f"no prepared object in {root}")
    if selected_only and not has_selection:
        raise typer.BadParameter(f"{root} has no committed objects.select unit")
    complexity_difficulty_png(cands, selected_only, output)
    n_sel = sum(c.selected for c in cands)
    typer.echo(complexity_table(cands, selected_only))
    typer.echo(f"{len(cands)} objects" + (f", {n_sel} selected" if has_selection else "") + f"; wrote {output}")


@app.command()
def preview(uid: Annotated[str, typer.Argument(help="Object id, e.g. ocrtoc--mug.")],
            output: Annotated[Path, typer.Option("-o", "--output", help="PNG to write.")],
            root: Annotated[Path, typer.Option(help="Dataset root holding objects.prepare (and objects.grasps).")],
            grasps: Annotated[int, typer.Option(help="How many grasps to draw.")] = 4) -> None:
    """Visual mesh, convex hulls and a few sampled grasps drawn as grippers (object frame)."""
    store = open_store(root)
    if uid not in store.committed_keys("objects.prepare"):
        raise typer.BadParameter(f"no prepared object {uid!r} in {root} (see `homegrasp objects report`)")
    gdir = store.unit_dir("objects.grasps", uid) if uid in store.committed_keys("objects.grasps") else None
    drawn = draw_object_preview(store.unit_dir("objects.prepare", uid), gdir, root_config(root).gripper, output, grasps)
    typer.echo(f"wrote {output} ({drawn['faces']} faces, {drawn['hulls']} hulls, {drawn['grasps']} grasps)")
