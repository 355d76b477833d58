"""``homegrasp inspect | stats | export``: look at one image of a dataset root
(``stages.dataset.inspection``), its statistics (``stages.dataset.dataset_stats``), and an
export to another tool's layout (``pipeline.io.export_gpnetplus``)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from homegrasp.pipeline.io.export_gpnetplus import export_dataset
from homegrasp.pipeline.store import default_cache_dir
from homegrasp.stages.dataset.dataset_stats import calibration_markdown, compute_stats, write_stats
from homegrasp.stages.dataset.inspection import render_inspection
from homegrasp.stages.sim.gripper_model import load_gripper

from .options import ROOT_HELP, fail, root_arg, root_config


def inspect(root: Annotated[str, typer.Argument(help=ROOT_HELP, callback=root_arg)],
            out: Annotated[Path, typer.Option("--out", "-o", help="Output PNG.")] = Path("inspect.png"),
            shard: Annotated[str | None, typer.Option(help="Shard (scenes.simulate unit key); default: first.")] = None,
            image: Annotated[int | None, typer.Option(help="Image row within the shard; default 0.")] = None) -> None:
    """Noisy depth (jet), segmentation and visible grasp contacts of one image, with the dataset's
    gripper drawn closed on a few of its successful grasps."""
    gripper = load_gripper(root_config(root).gripper, default_cache_dir())
    try:
        png = render_inspection(root, shard, image, gripper=gripper)
    except (FileNotFoundError, KeyError, IndexError) as exc:
        raise fail(exc) from None
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(png)
    typer.echo(f"wrote {out}")


def stats(root: Annotated[str, typer.Argument(help=ROOT_HELP, callback=root_arg)],
          out_dir: Annotated[Path, typer.Option("--out", "-o", help="Output directory.")] = Path("stats")) -> None:
    """Plots and a Markdown summary of the dataset (counts, positivity over β, outcomes, densities, coverage);
    prints the headline statistics side by side with the thesis's figures."""
    st = compute_stats(root)
    typer.echo(calibration_markdown(st))
    for p in write_stats(root, out_dir, st):
        typer.echo(f"wrote {p}")


def export(root: Annotated[str, typer.Argument(help=ROOT_HELP, callback=root_arg)],
           out_dir: Annotated[Path, typer.Option("--out", "-o", help="Output directory (one folder per split).")],
           format: Annotated[str, typer.Option("--format", help="Target layout.")] = "gpnetplus") -> None:
    """Write the dataset in another tool's layout (gpnetplus: the GP-net+ training code's files)."""
    try:
        counts = export_dataset(root, out_dir, format)
    except ValueError as exc:
        raise fail(exc) from None
    for split, n in counts.items():
        typer.echo(f"{split}: {n} images -> {out_dir / split}")


COMMANDS = (inspect, stats, export)  # top-level commands, mounted by ``app``
