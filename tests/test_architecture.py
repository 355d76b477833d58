"""The import graph runs one way (README "Layout", CONTRIBUTING "Layout"):

- ``homegrasp.cli`` is the top: the only importer of ``homegrasp.registry`` (which names the
  stages), and imported by nothing of the library;
- ``pipeline`` never imports ``stages`` nor the registry (it is handed the registry);
- ``schemas`` imports neither ``pipeline`` nor ``stages`` (nor anything else of ours);
- ``training`` imports only ``schemas`` and itself; ``object_sets`` never imports ``stages``;
- everything of ours is imported as ``homegrasp.…`` (or package-relative);
- no function-local imports except of the optional heavy dependencies in ``LOCAL_OK``.

The modules are read through the package tree ``homegrasp/`` and its committed links
``homegrasp/<folder> -> ../<folder>``, the tree that setuptools, mypy and IDEs see.
"""

from __future__ import annotations

import ast
import io
import os
import re
import tokenize
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "homegrasp"
# The top-level folders installed as sub-packages homegrasp.<folder> through the links.
LINKED = ("pipeline", "stages", "schemas", "training", "object_sets", "furniture_annotations")
CLI, REGISTRY = "homegrasp.cli", "homegrasp.registry"
# Imported where first used, never at module level: optional (torch; fsspec for URLs in the
# loader; pycollada for .dae files; ray in the Ray executor) or heavy native libraries whose
# import has side effects or costs (pybullet prints a banner; CoACD, manifold3d; matplotlib
# only for figures).
LOCAL_OK = {"torch", "ray", "pybullet", "pybullet_data", "pybullet_utils", "coacd", "collada", "manifold3d",
            "matplotlib", "mpl_toolkits", "fsspec"}


def _modules():
    """(module name, path, is a package) of every module of the package tree, links followed."""
    for dirpath, dirnames, filenames in os.walk(PACKAGE, followlinks=True):
        dirnames[:] = sorted(d for d in dirnames if d != "__pycache__")
        rel = Path(dirpath).relative_to(PACKAGE)
        for f in sorted(filenames):
            if f.endswith(".py"):
                parts = [*rel.parts] + ([] if f == "__init__.py" else [f[:-3]])
                yield ".".join(["homegrasp", *parts]), Path(dirpath) / f, f == "__init__.py"


def _imports(name: str, path: Path, is_pkg: bool):
    """(imported module, node, inside a function) for every import statement of a module."""
    tree = ast.parse(path.read_text(), str(path))
    base = name.split(".") if is_pkg else name.split(".")[:-1]

    def visit(node, in_func):
        for child in ast.iter_child_nodes(node):
            func = in_func or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                for a in child.names:
                    yield a.name, child, in_func
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    mod = ".".join(base[:len(base) - child.level + 1] + ([child.module] if child.module else []))
                else:
                    mod = child.module or ""
                yield mod, child, in_func
                for a in child.names:  # "from homegrasp import stages" imports a sub-package
                    yield f"{mod}.{a.name}", child, in_func
            yield from visit(child, func)

    yield from visit(tree, False)


def _package_of(mod: str) -> str | None:
    """The sub-package of ours (``homegrasp.pipeline``, ``homegrasp.cli``, ...) ``mod`` belongs to,
    ``homegrasp`` for the top-level modules, None for a third-party module."""
    parts = mod.split(".")
    if parts[0] != "homegrasp":
        return None
    return ".".join(parts[:2]) if len(parts) > 1 and parts[1] in (*LINKED, "cli") else "homegrasp"


def _violations(modules=None):
    out = []
    for name, path, is_pkg in (_modules() if modules is None else modules):
        where = str(path.relative_to(PACKAGE)) if path.is_relative_to(PACKAGE) else path.name
        own = _package_of(name)
        for mod, node, in_func in _imports(name, path, is_pkg):
            at = f"{where}:{node.lineno}"
            top = mod.split(".")[0]
            if top in LINKED and (isinstance(node, ast.Import) or not node.level):
                out.append(f"{at}: imports {mod!r}; use homegrasp.{mod} (one import package)")
            target = _package_of(mod)
            if in_func and top not in LOCAL_OK:
                out.append(f"{at}: function-local import of {mod!r} (only {sorted(LOCAL_OK)} may be)")
            if target is None or target == own:
                continue
            if target == CLI:
                out.append(f"{at}: the library imports the CLI ({mod}); homegrasp.cli is the top of the graph")
            if (mod == REGISTRY or mod.startswith(REGISTRY + ".")) and own != CLI:
                out.append(f"{at}: only homegrasp.cli imports the registry ({mod}); hand it over as an argument")
            if own == "homegrasp.pipeline" and target == "homegrasp.stages":
                out.append(f"{at}: pipeline imports stages ({mod})")
            if own == "homegrasp.schemas":
                out.append(f"{at}: schemas imports {mod}")
            if own == "homegrasp.training" and target != "homegrasp.schemas":
                out.append(f"{at}: training imports {mod} (only schemas allowed)")
            if own == "homegrasp.object_sets" and target == "homegrasp.stages":
                out.append(f"{at}: object_sets imports stages ({mod})")
    return out


def test_dependencies_run_one_way():
    assert _violations() == []


def test_the_checker_sees_every_module():
    names = {n for n, _, _ in _modules()}
    assert {"homegrasp.pipeline.engine", "homegrasp.stages.scenes.scene_simulation", "homegrasp.schemas.shard",
            "homegrasp.training.loader", "homegrasp.registry", "homegrasp.cli.app"} <= names
    # every module of the repository's package folders is seen once, under one name
    on_disk = sorted(p.resolve() for folder in (*LINKED, "homegrasp") for p in (REPO / folder).rglob("*.py")
                     if "homegrasp" not in p.relative_to(REPO).parts[1:])
    seen = [p.resolve() for _, p, _ in _modules()]
    assert sorted(seen) == on_disk and len(set(seen)) == len(seen)


def test_the_package_links_are_committed_relative_links():
    for folder in LINKED:
        link = PACKAGE / folder
        assert link.is_symlink() and os.readlink(link) == f"../{folder}", link
        assert (link / "__init__.py").samefile(REPO / folder / "__init__.py")
    # every top-level folder that is a package (besides the tests and benchmarks) is linked
    tops = {p.parent.name for p in REPO.glob("*/__init__.py")} - {"homegrasp", "tests", "bench"}
    assert tops == set(LINKED)


def test_the_checker_catches_violations(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("import numpy\nfrom homegrasp.stages.sim import physics\n\n\ndef f():\n    import scipy\n")
    found = list(_imports("homegrasp.pipeline.bad", bad, False))
    assert [(m, f) for m, _, f in found] == [("numpy", False), ("homegrasp.stages.sim", False),
                                              ("homegrasp.stages.sim.physics", False), ("scipy", True)]


def test_the_rules_catch_registry_and_cli_imports(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("from homegrasp.registry import REGISTRY\nfrom homegrasp.cli import options\n"
                   "from homegrasp.stages.sim import physics\n")
    found = _violations([("homegrasp.pipeline.bad", bad, False)])
    assert [v.split(": ", 1)[1].split(" (")[0] for v in found] == [
        "only homegrasp.cli imports the registry", "only homegrasp.cli imports the registry",  # module, name
        "the library imports the CLI", "the library imports the CLI", "pipeline imports stages", "pipeline imports stages"]
    assert _violations([("homegrasp.cli.good", bad, False)]) == []


def test_tolerances_are_named_once_with_a_reason():
    """No ``1e-…`` literal in the library outside ``schemas/tolerances.py`` (configuration
    defaults in ``schemas/config/`` are fields with descriptions), and every constant there has
    a comment above it (its unit and why it has its value)."""
    literals = []
    for name, path, _ in _modules():
        if name == "homegrasp.schemas.tolerances" or name.startswith("homegrasp.schemas.config"):
            continue
        for tok in tokenize.generate_tokens(io.StringIO(path.read_text()).readline):
            if tok.type == tokenize.NUMBER and re.fullmatch(r"1(\.0*)?e-\d+", tok.string.lower()):
                literals.append(f"{path.relative_to(PACKAGE)}:{tok.start[0]}: {tok.string}")
    assert literals == []
    lines = (REPO / "schemas" / "tolerances.py").read_text().splitlines()
    names = [(i, m.group(1)) for i, line in enumerate(lines) if (m := re.match(r"([A-Z][A-Z0-9_]*) = ", line))]
    assert len(names) >= 20
    for i, name in names:
        above = i - 1
        while above >= 0 and re.match(r"[A-Z][A-Z0-9_]* = ", lines[above]):
            above -= 1  # a pair of constants under one comment
        assert lines[above].startswith("# "), f"{name}: no comment with its unit and reason"
