"""The ``homegrasp`` command (``app.app``): the top of the import graph.

One module per command group, each a thin typer layer over library calls: it parses the
options (``options``: dataset roots, ``--set``, presets and config files, a root's stored
configuration), calls one function of ``pipeline`` or a stage family, and prints what it
returns. This package is the only one that hands ``homegrasp.registry`` to the engine and
the checker; nothing of the library imports it.
"""
