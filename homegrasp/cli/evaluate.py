"""``homegrasp evaluate | evaluate-report | train-gpnetplus``: simulated grasping trials, their report
(SPEC §10, ``stages.evaluation.report_figures``), and the small GP-net+ network the ``gpnetplus``
proposer runs (``training.gpnetplus_model``).

``evaluate`` runs the ``evaluation.trials`` stage of a proposer (and everything it needs:
objects, grasps, furniture, the evaluation scenes) through the engine, locally or on Ray
like ``run`` (committed units are skipped, a killed evaluation resumes), then writes the
report of every proposer evaluated in the root. ``evaluate-report`` only writes the report.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from homegrasp.pipeline.engine import IncompleteInputs, run_pipeline, topo_order
from homegrasp.pipeline.store import LockHeld
from homegrasp.registry import EVALUATION, REGISTRY
from homegrasp.schemas.config import HomegraspConfig
from homegrasp.stages.evaluation.report_figures import summary_lines, write_report
from homegrasp.training.augment import AugmentConfig
from homegrasp.training.gpnetplus_model import (
    TrainConfig,
    load_training_images,
    load_validation_items,
    save_checkpoint,
    write_train_log,
)
from homegrasp.training.gpnetplus_model import train_gpnetplus as train_network

from .options import fail, parse_set, resolve_config, root_config


def _write_report(root: Path, output: Path, cfg: HomegraspConfig) -> None:
    """Write the report of every proposer in ``root`` to ``output`` and print its summary."""
    reports = write_report(root, output, cfg)
    for line in summary_lines(reports):
        typer.echo(line)
    if not reports:
        typer.echo(f"no committed evaluation trials in {root}")
    typer.echo(f"report written to {output}")


def evaluate(
    out: Annotated[Path, typer.Option("--out", "-o", help="Evaluation root (created if missing).")],
    preset: Annotated[str | None, typer.Option(help="sim-tabletop | sim-domestic (or any preset with an "
                                               "evaluation section).")] = "sim-domestic",
    proposer: Annotated[str, typer.Option(help="oracle | antipodal-depth | gpnetplus | module:callable | "
                                          "path/to/file.py[:callable].")] = "oracle",
    option: Annotated[list[str], typer.Option("--option", help="Proposer option key=value (YAML value).")] = [],
    config: Annotated[Path | None, typer.Option("--config", help="YAML config file (over the preset).")] = None,
    scenes: Annotated[int | None, typer.Option(help="Number of evaluation scenes (evaluation.n_scenes).")] = None,
    executor: Annotated[str, typer.Option(help="local | ray")] = "local",
    workers: Annotated[int | None, typer.Option(help="Local processes (default: all cores; 1 = in-process).")] = None,
    ray_address: Annotated[str | None, typer.Option(help="host:port of a running Ray cluster, or 'auto'.")] = None,
    seed: Annotated[int | None, typer.Option(help="Master seed.")] = None,
    set_: Annotated[list[str], typer.Option("--set", help="Override a config field: key.path=value.")] = [],
    report: Annotated[Path | None, typer.Option(help="Report directory (default ROOT/report).")] = None,
) -> None:
    """Evaluate a grasp proposer in simulated trials (sim-tabletop / sim-domestic); write the report."""
    sets = [*set_, *([f"evaluation.n_scenes={scenes}"] if scenes is not None else [])]
    data = resolve_config(preset, config, None, seed, sets).model_dump(mode="json")
    data["evaluation"].update(proposer=proposer, proposer_options=parse_set(option))
    cfg = HomegraspConfig.model_validate(data)
    if cfg.evaluation.setup == "none":
        typer.echo("error: the configuration has evaluation.setup = none (use --preset sim-tabletop or "
                   "sim-domestic)", err=True)
        raise typer.Exit(2)
    try:
        EVALUATION.load_proposer(proposer, cfg.evaluation.proposer_options)
    except ValueError as exc:
        raise fail(exc) from None
    try:
        rep = run_pipeline(cfg, out, REGISTRY, stages=topo_order(REGISTRY, [EVALUATION.trials_stage]), executor=executor,
                           workers=workers, ray_address=ray_address, echo=typer.echo)
    except (LockHeld, IncompleteInputs, ValueError) as exc:
        raise fail(exc) from None
    for s in rep.stages:
        typer.echo(f"  {s.name:20s} {s.total:6d} units: {s.skipped} already done, {s.ran} ran, {s.failed} failed")
    _write_report(out, report or out / "report", cfg)
    if rep.failed:
        typer.echo("some units failed permanently: see `homegrasp status ROOT`", err=True)
        raise typer.Exit(1)

def train_gpnetplus(
    root: Annotated[Path, typer.Argument(help="Dataset root (scenes.simulate shards).")],
    output: Annotated[Path, typer.Option("--output", "-o", help="NPZ checkpoint to write.")],
    split: Annotated[str, typer.Option(help="Split to train on.")] = "train",
    balanced: Annotated[str | None, typer.Option(help="Only the images of this balanced view.")] = None,
    images: Annotated[int | None, typer.Option(help="Train on the first N images of the split (default all).",
                                               min=1)] = None,
    subset_seed: Annotated[int | None, typer.Option(help="Take the first N images of a permutation drawn from this "
                                                    "seed (nested over N) instead of the split's order.")] = None,
    steps: Annotated[int, typer.Option(help="Adam steps (0: the untrained network of --seed).", min=0)] = 600,
    batch: Annotated[int, typer.Option(help="Crops per step.", min=1)] = 8,
    crop: Annotated[int, typer.Option(help="Crop side (px, full resolution).", min=16)] = 160,
    lr: Annotated[float, typer.Option(help="Initial learning rate (cosine decay to lr/10).")] = 0.001,
    widths: Annotated[str, typer.Option(help="U-Net features per level, comma-separated.")] = "16,32,64,64",
    norm: Annotated[str, typer.Option(help="U-Net normalisation: batch (running statistics at evaluation: crops "
                                      "and full images alike) | group (the earlier networks).")] = "batch",
    flip: Annotated[float, typer.Option(help="Probability of a mirror flip per crop.")] = 0.5,
    noise: Annotated[float, typer.Option(help="Disparity noise sigma (px) added per crop (0: none).")] = 0.125,
    uniform_crops: Annotated[float, typer.Option(help="Share of crops drawn anywhere in the image (the rest about "
                                                 "a labelled grasp).", min=0.0, max=1.0)] = 0.25,
    val_split: Annotated[str, typer.Option(help="Split of the validation loss.")] = "val",
    val_images: Annotated[int, typer.Option(help="Validation images (evenly spread over the split).",
                                            min=0)] = 16,
    log: Annotated[Path | None, typer.Option(help="Training log (JSON) to write.")] = None,
    seed: Annotated[int, typer.Option(help="Seed of the initial weights and of the crops.")] = 0,
    threads: Annotated[int, typer.Option(help="Torch threads.", min=1)] = 1,
    device: Annotated[str, typer.Option(help="cpu | cuda")] = "cpu",
) -> None:
    """Train the GP-net+ U-Net (training/gpnetplus_model.py) on ROOT and write an NPZ checkpoint
    for ``homegrasp evaluate --proposer gpnetplus --option checkpoint=FILE`` (needs PyTorch)."""
    try:
        train_images = load_training_images(str(root), split, images, balanced, subset_seed=subset_seed)
    except FileNotFoundError as exc:
        raise fail(exc) from None
    if not train_images:
        typer.echo(f"error: no {split} images in {root}", err=True)
        raise typer.Exit(2)
    val_items = load_validation_items(str(root), val_split, val_images) if val_images else []
    cfg = TrainConfig(steps=steps, batch=batch, lr=lr, lr_final=lr / 10, seed=seed, threads=threads, device=device,
                      arch={"kind": "unet", "widths": [int(w) for w in widths.split(",")], "norm": norm},
                      augment=AugmentConfig(crop_px=crop, flip_probability=flip, noise_sigma_px=noise,
                                                  uniform_crop_probability=uniform_crops))
    net, train_log = train_network(train_images, val_items, cfg, echo=typer.echo)
    save_checkpoint(net, output)
    if log is not None:
        write_train_log(train_log, log)
    first = train_log.step_loss[0] if train_log.step_loss else float("nan")
    last = float(np.mean(train_log.step_loss[-10:])) if train_log.step_loss else float("nan")
    typer.echo(f"trained on {len(train_images)} images, {steps} steps of {batch} crops: loss {first:.2f} -> "
               f"{last:.2f}; {train_log.cpu_s:.0f} CPU-s; wrote {output}")

def evaluate_report(
    root: Annotated[Path, typer.Argument(help="Evaluation root.")],
    output: Annotated[Path | None, typer.Option("--output", "-o", help="Report directory (default ROOT/report).")] = None,
) -> None:
    """Write the evaluation report of every proposer in ROOT: report.json, CSV tables, figures."""
    _write_report(root, output or root / "report", root_config(root))


COMMANDS = (evaluate, train_gpnetplus, evaluate_report)  # top-level commands, mounted by ``app``
