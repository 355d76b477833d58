"""``homegrasp run | status``: run the pipeline on a dataset root (or print its plan), and the
per-stage state of a root."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from homegrasp.pipeline.engine import IncompleteInputs, Planner, StageDryRun, plan_run, run_pipeline, topo_order
from homegrasp.pipeline.io.report import repair_notes
from homegrasp.pipeline.store import LockHeld, RootError, open_store
from homegrasp.registry import REGISTRY

from .options import PRESET_HELP, ROOT_HELP, fail, resolve_config, root_arg, root_config


def run(
    out: Annotated[str, typer.Option("--out", "-o", help=ROOT_HELP + " Created if missing.", callback=root_arg)],
    preset: Annotated[str | None, typer.Option(help=PRESET_HELP)] = None,
    config: Annotated[Path | None, typer.Option("--config", help="YAML config file (over the preset).")] = None,
    split: Annotated[str | None, typer.Option(help="train | val | test | all")] = None,
    stages: Annotated[str | None, typer.Option(help="Comma-separated stages to run (default: all).")] = None,
    executor: Annotated[str, typer.Option(help="local | ray")] = "local",
    workers: Annotated[int | None, typer.Option(help="Local processes (default: all cores; 1 = in-process).")] = None,
    ray_address: Annotated[str | None, typer.Option(help="host:port of a running Ray cluster, or 'auto'.")] = None,
    seed: Annotated[int | None, typer.Option(help="Master seed.")] = None,
    reference_mode: Annotated[bool, typer.Option("--reference-mode", help="Grasp test: full dynamic physics for every orientation, no prefilter.")] = False,
    set_: Annotated[list[str], typer.Option("--set", help="Override a config field: key.path=value (YAML value).")] = [],
    stage_plugin: Annotated[list[Path], typer.Option(help="Extra stages from a Python file (STAGES tuple).")] = [],
    dry_run: Annotated[bool, typer.Option("--dry-run", help="Print the plan (units to run, redo, retry, skip, and "
                                          "why) and exit; writes nothing.")] = False,
) -> None:
    """Run the pipeline (or some stages) on a dataset root; committed units are skipped."""
    cfg = resolve_config(preset, config, split, seed, set_, reference_mode)
    stage_list = [s.strip() for s in stages.split(",")] if stages else None
    if dry_run:
        try:
            plan = plan_run(cfg, out, REGISTRY, stages=stage_list, plugins=tuple(str(p) for p in stage_plugin))
        except (IncompleteInputs, ValueError) as exc:
            raise fail(exc) from None
        _echo_plan(out, plan)
        return
    try:
        report = run_pipeline(cfg, out, REGISTRY, stages=stage_list,
                              executor=executor, workers=workers, ray_address=ray_address,
                              plugins=tuple(str(p) for p in stage_plugin), echo=typer.echo)
    except (LockHeld, IncompleteInputs, ValueError, RootError) as exc:
        raise fail(exc) from None
    for s in report.stages:
        typer.echo(f"  {s.name:20s} {s.total:6d} units: {s.skipped} already done, {s.ran} ran, {s.failed} failed"
                   + (f" ({s.seconds:.1f} s)" if s.ran or s.failed else ""))
    typer.echo(f"run {report.run_id}: {report.ran} units ran, {report.failed} failed, {report.seconds:.1f} s")
    if report.failed:
        typer.echo("some units failed permanently: see `homegrasp status ROOT`", err=True)
        raise typer.Exit(1)


def _echo_plan(root: str, plan: list[StageDryRun]) -> None:
    """The dry-run plan: one line per stage, then one per unit that would run."""
    typer.echo(f"dry run on {root}: nothing is written")
    for st in plan:
        typer.echo(f"  {st.name:20s} {len(st.units):6d} units: {st.count('run')} run, {st.count('redo')} redo, "
                   f"{st.count('retry')} retry, {st.count('skip')} skip")
        if st.pending_inputs and st.count("skip"):
            typer.echo("    note: inputs with units to run first: "
                       + ", ".join(f"{d} ({n})" for d, n in st.pending_inputs.items())
                       + "; the skipped units that read them are redone if their outputs change")
        for u in st.units:
            if u.action != "skip":
                typer.echo(f"    {u.action:5s} {st.name}/{u.key}: {u.reason}")
    todo = sum(len(st.units) - st.count("skip") for st in plan)
    typer.echo(f"plan: {todo} units to run" if todo else "plan: nothing to do: every unit is already committed")


def status(
    root: Annotated[str, typer.Argument(help=ROOT_HELP, callback=root_arg)],
    stage_plugin: Annotated[list[Path], typer.Option(help="Extra stages from a Python file.")] = [],
    errors: Annotated[int, typer.Option(help="Show this many recent errors per stage.")] = 5,
) -> None:
    """Per stage: done / failed / pending units (for the root's last configuration), and recent errors."""
    cfg = root_config(root)
    store = open_store(root)
    all_stages = REGISTRY.with_plugins(tuple(str(p.resolve()) for p in stage_plugin))
    with_records = set(store.stages_with_records())
    wanted = [s for s in all_stages if s in with_records]
    planner = Planner(cfg, store, all_stages)
    bad = False
    for name in topo_order(all_stages, wanted or None):
        plan = planner.plan(name)
        current = plan.current(store)
        fails = {k: f for k, f in store.failures(name).items() if k in plan.expected and k not in current}
        pending = len(plan.keys) - len(current) - len(fails)
        typer.echo(f"{name:20s} done {len(current):5d}   failed {len(fails):4d}   pending {pending:5d}")
        for key, f in list(fails.items())[:errors]:
            bad = True
            typer.echo(f"    {key}: [{f.kind}] {f.exception_type}: {f.message.splitlines()[0] if f.message else ''}")
        if name == "objects.prepare":
            repaired = {k: n for k, n in repair_notes(root).items() if k in current}
            if repaired:
                typer.echo(f"    repaired {len(repaired)} (see `homegrasp objects report ROOT`):")
            for key, notes in list(repaired.items())[:errors]:
                typer.echo(f"    {key}: " + "; ".join(notes))
    raise typer.Exit(1 if bad else 0)


COMMANDS = (run, status)  # top-level commands, mounted by ``app``
