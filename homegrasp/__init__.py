"""homegrasp: one import package over the repository's top-level folders.

The folders stay at the top level of the repository (``pipeline/``, ``stages/``,
``schemas/``, ``training/``, ``object_sets/``, ``furniture_annotations/``) and are
sub-packages of this one (``homegrasp.pipeline``, ``homegrasp.stages``, ...) through the
committed relative links ``homegrasp/<folder> -> ../<folder>``: this directory is a real
package tree for setuptools, mypy and IDEs alike. Nothing else is put on ``sys.path``:
``import pipeline`` fails after ``pip install .``.
"""

from homegrasp.pipeline import __version__

__all__ = ["__version__"]
