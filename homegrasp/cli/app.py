"""The typer app of the ``homegrasp`` console script (``python -m homegrasp.cli``): every command
group mounted once, at import, with no look at ``sys.argv``."""

from __future__ import annotations

import typer

from . import cache, check, config, dataset, evaluate, furniture, objects, run

app = typer.Typer(help="homegrasp: resumable, deterministic generation of 6-DoF grasp datasets in domestic scenes.",
                  no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False)
for _group in (run, check, config, dataset, evaluate):
    for _command in _group.COMMANDS:
        app.command()(_command)
app.add_typer(config.app, name="config")
app.add_typer(objects.app, name="objects")
app.add_typer(furniture.app, name="furniture")
app.add_typer(cache.app, name="cache")


def main() -> None:  # pragma: no cover
    app()
