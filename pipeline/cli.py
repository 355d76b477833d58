"""The ``homegrasp`` command: a thin typer layer over library calls.

The entry point: it hands ``homegrasp.registry.REGISTRY`` to the engine and the checker."""

from __future__ import annotations

import importlib
import importlib.util
import sys
from pathlib import Path
from typing import Annotated

import typer
import yaml
import zarr

from homegrasp.registry import REGISTRY
from homegrasp.schemas.config import ConfigError, HomegraspConfig, list_presets, load_config
from homegrasp.schemas.config.check import DeepCheckConfig

from .check import check_path, deep_check_root, relocate
from .cli_args import ROOT_HELP, root_arg
from .engine import IncompleteInputs, Planner, StageDryRun, plan_run, run_pipeline, topo_order
from .io.report import repair_notes
from .layout_doc import layout_markdown
from .store import LockHeld, RootError, Store

app = typer.Typer(help="homegrasp: resumable, deterministic generation of 6-DoF grasp datasets in domestic scenes.",
                  no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False)
config_app = typer.Typer(help="Show and validate configurations.", no_args_is_help=True)
app.add_typer(config_app, name="config")


def _parse_set(items: list[str]) -> dict:
    """``a.b.c=value`` pairs (value parsed as YAML) -> nested dict."""
    out: dict = {}
    for item in items:
        if "=" not in item:
            raise typer.BadParameter(f"--set expects key.path=value, got {item!r}")
        path, raw = item.split("=", 1)
        node = out
        parts = path.strip().split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = yaml.safe_load(raw)
    return out


def _resolve(preset: str | None, config: Path | None, split: str | None, seed: int | None,
             sets: list[str], reference_mode: bool = False) -> HomegraspConfig:
    overrides = _parse_set(sets)
    run = overrides.setdefault("run", {})
    if split is not None:
        run["split"] = split
    if seed is not None:
        run["seed"] = seed
    if reference_mode:
        overrides.setdefault("scenes", {}).setdefault("grasp_test", {})["reference_mode"] = True
    try:
        return load_config(preset if preset or config is None else None, config, overrides)
    except ConfigError as exc:
        typer.echo(str(exc), err=True)
        raise typer.Exit(2) from None


@app.command()
def run(
    out: Annotated[str, typer.Option("--out", "-o", help=ROOT_HELP + " Created if missing.", callback=root_arg)],
    preset: Annotated[str | None, typer.Option(help=f"Embedded preset: {', '.join(list_presets())}.")] = None,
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
    cfg = _resolve(preset, config, split, seed, set_, reference_mode)
    stage_list = [s.strip() for s in stages.split(",")] if stages else None
    if dry_run:
        try:
            plan = plan_run(cfg, out, REGISTRY, stages=stage_list, plugins=tuple(str(p) for p in stage_plugin))
        except (IncompleteInputs, ValueError) as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2) from None
        _echo_plan(out, plan)
        return
    try:
        report = run_pipeline(cfg, out, REGISTRY, stages=stage_list,
                              executor=executor, workers=workers, ray_address=ray_address,
                              plugins=tuple(str(p) for p in stage_plugin), echo=typer.echo)
    except (LockHeld, IncompleteInputs, ValueError, RootError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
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


def _root_config(root: str) -> HomegraspConfig:
    try:
        attrs = dict(zarr.open_group(str(root), mode="r", zarr_format=3).attrs)
    except Exception as exc:  # noqa: BLE001
        typer.echo(f"error: {root} is not a homegrasp dataset root ({exc})", err=True)
        raise typer.Exit(2) from None
    try:
        return HomegraspConfig.model_validate(attrs["config"])
    except (KeyError, ValueError) as exc:
        typer.echo(f"error: the configuration stored in {root} does not match this homegrasp version "
                   f"({attrs.get('software_version', '?')}, schema {attrs.get('schema_version', '?')}):\n{exc}", err=True)
        raise typer.Exit(2) from None


@app.command()
def status(
    root: Annotated[str, typer.Argument(help=ROOT_HELP, callback=root_arg)],
    stage_plugin: Annotated[list[Path], typer.Option(help="Extra stages from a Python file.")] = [],
    errors: Annotated[int, typer.Option(help="Show this many recent errors per stage.")] = 5,
) -> None:
    """Per stage: done / failed / pending units (for the root's last configuration), and recent errors."""
    cfg = _root_config(root)
    store = Store(root)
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


@app.command()
def check(
    root: Annotated[str, typer.Argument(help=ROOT_HELP + " Or one local shard directory.", callback=root_arg)],
    stats: Annotated[bool, typer.Option("--stats", help="Also print counts per split.")] = False,
    max_print: Annotated[int, typer.Option(help="Print at most this many violations.")] = 200,
    stage_checks: Annotated[bool, typer.Option(help="Also run each stage's own record checks.")] = True,
    deep: Annotated[bool, typer.Option("--deep", help="Also check image-label consistency on a sample of images: "
                                       "visual meshes at the stored poses vs segmentation and clean depth, grasp "
                                       "contacts on the surfaces, contact de-projection (a dataset root only).")] = False,
    sample: Annotated[int, typer.Option(help="--deep: number of images checked (seeded sample).", min=1)] = 20,
    seed: Annotated[int, typer.Option(help="--deep: seed of the image sample.", min=0)] = 0,
    stage_plugin: Annotated[list[Path], typer.Option(help="Extra stages from a Python file (the root's plugin "
                                                          "stages: their units are checked, not unknown).")] = [],
) -> None:
    """Validate layout, dtypes, shapes, ranges, invariants and digests; exit 1 on any violation."""
    registry = REGISTRY.with_plugins(tuple(str(p.resolve()) for p in stage_plugin))
    result = check_path(root, registry, stage_checks=stage_checks)
    violations = list(result.violations)
    deep_results = []
    if deep:
        with deep_check_root(root, registry) as local_root:
            for st in registry.values():
                if st.deep_check is not None:
                    deep_results.append(st.deep_check(local_root, DeepCheckConfig(sample_images=sample, seed=seed)))
                    violations += [relocate(v, local_root, root) for v in deep_results[-1].violations]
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


@app.command()
def digest(root: Annotated[str, typer.Argument(help=ROOT_HELP, callback=root_arg)]) -> None:
    """Content digest over all committed outputs (independent of timing, hosts and worker count)."""
    value, n = Store(root).dataset_digest()
    typer.echo(f"{value}  ({n} units)")


@app.command()
def layout() -> None:
    """Print the versioned on-disk layout description (Markdown)."""
    typer.echo(layout_markdown(REGISTRY))


@config_app.command("show")
def config_show(
    preset: Annotated[str | None, typer.Option(help=f"Embedded preset: {', '.join(list_presets())}.")] = None,
    config: Annotated[Path | None, typer.Option("--config", help="YAML config file.")] = None,
    set_: Annotated[list[str], typer.Option("--set", help="Override: key.path=value.")] = [],
) -> None:
    """Print the fully resolved configuration as YAML."""
    cfg = _resolve(preset, config, None, None, set_)
    typer.echo(yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False))


@config_app.command("presets")
def config_presets() -> None:
    """List the embedded presets."""
    for name in list_presets():
        typer.echo(name)


CORE_COMMANDS = {"run", "status", "check", "digest", "layout", "config"}


def _mount_optional() -> None:
    # Sub-commands owned by their stage modules (they import matplotlib, trimesh, ...).
    # A core command does not pay for importing them: seconds on a busy laptop.
    words = [a for a in sys.argv[1:] if not a.startswith("-")]
    if words and words[0] in CORE_COMMANDS and Path(sys.argv[0]).name in ("homegrasp", "cli.py", "-m"):
        return
    if importlib.util.find_spec("homegrasp.pipeline.cli_furniture") is not None:
        app.add_typer(importlib.import_module("homegrasp.pipeline.cli_furniture").app, name="furniture")
    if importlib.util.find_spec("homegrasp.pipeline.cli_objects") is not None:
        app.add_typer(importlib.import_module("homegrasp.pipeline.cli_objects").app, name="objects")
    if importlib.util.find_spec("homegrasp.pipeline.cli_dataset") is not None:
        importlib.import_module("homegrasp.pipeline.cli_dataset").register(app)
    app.add_typer(importlib.import_module("homegrasp.pipeline.cli_cache").app, name="cache")
    if importlib.util.find_spec("homegrasp.pipeline.cli_evaluate") is not None:
        importlib.import_module("homegrasp.pipeline.cli_evaluate").register(app, _parse_set, _resolve, _root_config)


_mount_optional()


def main() -> None:  # pragma: no cover
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
