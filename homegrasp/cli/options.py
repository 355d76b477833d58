"""Option parsing and resolution shared by every command module: dataset-root arguments,
``--set key.path=value`` overrides, preset/config resolution, a root's stored configuration."""

from __future__ import annotations

from pathlib import Path

import typer
import yaml
import zarr

from homegrasp.pipeline.store import RootError, parse_root
from homegrasp.schemas.config import ConfigError, HomegraspConfig, list_presets, load_config

ROOT_HELP = "Dataset root: a local directory or an object-store URL (s3://bucket/prefix, any writable fsspec URL)."
PRESET_HELP = f"Embedded preset: {', '.join(list_presets())}."


def root_arg(value: str) -> str:
    """Typer callback of every dataset-root argument: a local path or a fsspec URL (never
    a URL silently turned into a local folder such as ``s3:``)."""
    try:
        return parse_root(value)
    except RootError as exc:
        raise typer.BadParameter(str(exc)) from None


def parse_set(items: list[str]) -> dict:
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


def resolve_config(preset: str | None, config: Path | None, split: str | None, seed: int | None,
                   sets: list[str], reference_mode: bool = False) -> HomegraspConfig:
    """The configuration of a command: ``preset`` (or ``config`` over it), then ``split``, ``seed``,
    ``--reference-mode`` and the ``--set`` overrides; exit 2 with the reason on an invalid one."""
    overrides = parse_set(sets)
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


def root_config(root: str | Path) -> HomegraspConfig:
    """The configuration stored in a dataset root's attributes; exit 2 with the reason when
    ``root`` is no dataset root or its configuration does not match this version."""
    try:
        attrs = dict(zarr.open_group(str(root), mode="r", zarr_format=3).attrs)
    except Exception as exc:  # any reason zarr cannot open it (missing, not zarr v3, unreadable) is reported
        typer.echo(f"error: {root} is not a homegrasp dataset root ({exc})", err=True)
        raise typer.Exit(2) from None
    try:
        return HomegraspConfig.model_validate(attrs["config"])
    except (KeyError, ValueError) as exc:
        typer.echo(f"error: the configuration stored in {root} does not match this homegrasp version "
                   f"({attrs.get('software_version', '?')}, schema {attrs.get('schema_version', '?')}):\n{exc}", err=True)
        raise typer.Exit(2) from None


def fail(exc: Exception) -> typer.Exit:
    """Print ``error: <exc>`` to stderr; the exit (status 2) to raise ``from None``."""
    typer.echo(f"error: {exc}", err=True)
    return typer.Exit(2)
