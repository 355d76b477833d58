"""``python -m homegrasp.cli``: the ``homegrasp`` command."""

from homegrasp.cli.app import app

app()
