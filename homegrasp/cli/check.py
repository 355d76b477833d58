"""``homegrasp check | digest``: validate a dataset root (or one shard), and its content digest."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from homegrasp.pipeline.check import check_path
from homegrasp.pipeline.store import open_store
from homegrasp.registry import REGISTRY
from homegrasp.schemas.config.check import DeepCheckConfig

from .options import ROOT_HELP, root_arg


def check(
    root: Annotated[str, typer.Argument(help=ROOT_HELP + " Or one local shard directory.", callback=root_arg)],
    stats: Annotated[bool, typer.Option("--stats", help="Also print counts per split.")] = False,
    max_print: Annotated[int, typer.Option(help="Print at most this many violations.")] = 200,
    stage_checks: Annotated[bool, typer.Option(help="Also run each stage's own record checks.")] = True,
    deep: Annotated[bool, typer.Option("--deep", help="Also check image-label consistency on a sample of images: "
                                       "visual meshes at the stored poses vs segmentation and clean depth, grasp "
                                       "contacts on the surfaces, contact de-projection (a dataset root only); on an "
                                       "object-store root every unit's bytes are read, also those the bucket "
                                       "listing verifies otherwise.")] = False,
    sample: Annotated[int, typer.Option(help="--deep: number of images checked (seeded sample).", min=1)] = 20,
    seed: Annotated[int, typer.Option(help="--deep: seed of the image sample.", min=0)] = 0,
    stage_plugin: Annotated[list[Path], typer.Option(help="Extra stages from a Python file (the root's plugin "
                                                          "stages: their units are checked, not unknown).")] = [],
) -> None:
    """Validate layout, dtypes, shapes, ranges, invariants and digests; exit 1 on any violation."""
    registry = REGISTRY.with_plugins(tuple(str(p.resolve()) for p in stage_plugin))
    result = check_path(root, registry, stage_checks=stage_checks, read_all=deep)
    violations = list(result.violations)
    deep_results = []
    if deep:  # read where the root is (an object store: sampled shards and the objects they show)
        for st in registry.values():
            if st.deep_check is not None:
                deep_results.append(st.deep_check(root, DeepCheckConfig(sample_images=sample, seed=seed)))
                violations += deep_results[-1].violations
    for v in violations[:max_print]:
        typer.echo(f"VIOLATION {v.path}" + (f"[{v.index}]" if v.index is not None else "") + f": {v.message}")
    if len(violations) > max_print:
        typer.echo(f"... and {len(violations) - max_print} more")
    typer.echo(f"checked {result.units} units, {result.arrays} arrays: {len(result.violations)} violations")
    for deep_result in deep_results:
        _echo_deep(deep_result)
    if stats:
        for split, counts in sorted(result.split_counts.items()):
            typer.echo(f"  {split}: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
    raise typer.Exit(1 if violations else 0)


def _echo_deep(res) -> None:
    """Per-object medians of a deep check, then its summary line."""
    cols = ("instances", "coverage", "depth_share", "depth_median_mm", "grasps", "contact_mm", "table_mm",
            "deprojection_mm", "hull_mm")
    typer.echo("deep check, per-object medians (coverage and depth_share are shares; distances in mm; hull_mm: "
               "signed contact distance from the collision hulls, reported only):")
    typer.echo(f"  {'object':40s} " + " ".join(f"{c:>15s}" for c in cols))

    def fmt(row: dict, c: str) -> str:
        if c not in row:
            return f"{'-':>15s}"
        return f"{row[c]:15d}" if c in ("instances", "grasps") else f"{row[c]:15.4f}"

    for oid, row in res.medians().items():
        typer.echo(f"  {oid:40s} " + " ".join(fmt(row, c) for c in cols))
    typer.echo(f"  {'(all)':40s} " + " ".join(fmt({**res.overall(), "instances": res.instances, "grasps": res.grasps}, c)
                                            for c in cols))
    typer.echo(f"deep-checked {res.images} images, {res.instances} instances, {res.grasps} grasps: "
               f"{len(res.violations)} violations")


def digest(
    root: Annotated[str, typer.Argument(help=ROOT_HELP, callback=root_arg)],
    stage_plugin: Annotated[list[Path], typer.Option(help="Extra stages from a Python file (the root's plugin "
                                                          "stages; as check and status accept).")] = [],
) -> None:
    """Content digest over all committed outputs (independent of timing, hosts and worker count);
    units of a stage neither registered nor in a ``--stage-plugin`` file count too, with a note."""
    registry = REGISTRY.with_plugins(tuple(str(p.resolve()) for p in stage_plugin))
    store = open_store(root)
    unknown = [s for s in store.done_stages() if s not in registry]
    if unknown:
        typer.echo(f"note: units of unknown stages counted: {', '.join(unknown)} (their --stage-plugin files "
                   "name them)", err=True)
    value, n = store.dataset_digest()
    typer.echo(f"{value}  ({n} units)")


COMMANDS = (check, digest)  # top-level commands, mounted by ``app``
