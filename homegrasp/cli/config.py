"""``homegrasp config show | presets`` and ``homegrasp layout``: resolved configurations, the
embedded presets, and the versioned on-disk layout description."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
import yaml

from homegrasp.pipeline.layout_doc import layout_markdown
from homegrasp.registry import REGISTRY
from homegrasp.schemas.config import list_presets

from .options import PRESET_HELP, resolve_config

app = typer.Typer(help="Show and validate configurations.", no_args_is_help=True)


@app.command("show")
def config_show(
    preset: Annotated[str | None, typer.Option(help=PRESET_HELP)] = None,
    config: Annotated[Path | None, typer.Option("--config", help="YAML config file.")] = None,
    set_: Annotated[list[str], typer.Option("--set", help="Override: key.path=value.")] = [],
) -> None:
    """Print the fully resolved configuration as YAML."""
    cfg = resolve_config(preset, config, None, None, set_)
    typer.echo(yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False))


@app.command("presets")
def config_presets() -> None:
    """List the embedded presets."""
    for name in list_presets():
        typer.echo(name)


def layout() -> None:
    """Print the versioned on-disk layout description (Markdown)."""
    typer.echo(layout_markdown(REGISTRY))


COMMANDS = (layout,)  # top-level commands, mounted by ``app``; the ``config`` group is ``app``
