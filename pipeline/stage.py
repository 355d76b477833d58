"""What a stage is: a pure-ish function of (config, inputs, unit key, seeded RNG).

A stage module defines one ``Stage``; ``homegrasp/registry.py`` lists them in a
``StageRegistry``, which the CLI (``homegrasp.cli``) hands to the engine, the
checker and (by module path, in the unit payload) to the workers. ``pipeline`` never
imports a stage module by name.
The engine decides what runs, where and when it is done; the stage only computes
and writes into the private directory ``ctx.out_dir`` it is handed. It must not
write anywhere else (except the content-addressed cache ``ctx.cache_dir``).

Error contract:
- raise ``UnitRejected(reason)`` for bad input (broken mesh, wrong units, ...):
  deterministic, not retried, recorded in the failures table with the reason;
- any other exception is retried (bounded) and then recorded as a failure.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from homegrasp.schemas.layout import GroupSpec

from .seeding import child_rng

if TYPE_CHECKING:
    from homegrasp.schemas.config import HomegraspConfig

    from .inputs import StageInputs


class UnitRejected(Exception):
    """Bad input: the unit cannot be produced. The message is the specific reason."""


@dataclass
class UnitContext:
    """Everything a unit run may use. ``rng`` is its only source of randomness."""

    config: HomegraspConfig
    stage: str
    key: str
    rng: np.random.Generator
    seed_entropy: tuple[int, ...]
    out_dir: Path
    inputs: StageInputs
    cache_dir: Path
    counters: dict[str, float] = field(default_factory=dict)

    def count(self, name: str, value: float = 1) -> None:
        """Add to a counter reported in the done record and the run log (e.g. decompositions)."""
        self.counters[name] = self.counters.get(name, 0) + value

    def child_rng(self, *words: int | str) -> np.random.Generator:
        """An independent generator for a sub-part of the unit (e.g. one scene of a batch)."""
        return child_rng(self.seed_entropy, *words)


@dataclass(frozen=True)
class UnitLayout:
    """A declared Zarr group of a stage's unit: ``subpath`` inside the unit directory
    ("" = the unit directory itself) and its layout ``spec`` (``schemas/``)."""

    subpath: str
    spec: GroupSpec


# A unit check: (unit_dir, data, ids) -> [(path, index, message)]. ``data`` holds the arrays
# the generic layout validation read, by "<subpath>/<group path>/<array>" (subpath "" gives
# "<group path>/<array>"), already checked for dtype, shape, range and finiteness; ``ids``
# resolves committed unit keys of other stages (``ids.committed(stage)``, None without a
# root). ``path`` is relative to the unit directory (or absolute); ``index`` may be None.
UnitCheck = Callable[[Path, dict[str, np.ndarray], Any], list[tuple[str, Any, str]]]


@dataclass(frozen=True)
class Stage:
    """A pipeline stage.

    name:            dotted name, also the directory of its outputs under the root.
    inputs:          names of upstream stages whose committed outputs it reads.
    config_sections: dotted config paths that change its outputs (fingerprinted).
    version:         bump when the algorithm changes its outputs.
    list_units:      (config) -> ordered unit keys ([A-Za-z0-9._-]+) to produce.
    run_unit:        (ctx) -> None; writes the unit's outputs into ctx.out_dir.
    unit_inputs:     optional (config, key) -> {input stage: [keys]} when a unit reads only some
                     upstream units (e.g. objects.grasps/X reads objects.prepare/X); its
                     fingerprint then depends on those units only. Default: all of them.
    unit_salts:      optional (config) -> {key: text}: per-unit fingerprint material that is
                     not config (e.g. an object-set manifest's rules for that object).
    layouts:         the declared Zarr groups of a unit (``UnitLayout``): ``homegrasp layout``
                     prints them and ``homegrasp check`` validates them (dtype, shape, range...).
    checks:          ``UnitCheck`` functions for the invariants the layout cannot express; each
                     invariant is tested by exactly one check (and never by the layout as well).
    deep_check:      optional (root, DeepCheckConfig) -> result with ``violations`` (``check --deep``).
    unit_cost:       optional (config, key, inputs) -> the unit's estimated cost (any unit, e.g.
                     expected objects × images of its scenes), computed on the driver from the
                     committed inputs: units are dispatched largest first (``pipeline.scheduling``).
                     It only orders dispatch; raise ``UnitRejected`` for a key it cannot estimate.
    """

    name: str
    inputs: tuple[str, ...]
    config_sections: tuple[str, ...]
    version: str
    list_units: Callable[[HomegraspConfig], list[str]]
    run_unit: Callable[[UnitContext], None]
    unit_inputs: Callable[[HomegraspConfig, str], dict[str, list[str]]] | None = None
    unit_salts: Callable[[HomegraspConfig], dict[str, str]] | None = None
    layouts: tuple[UnitLayout, ...] = ()
    checks: tuple[UnitCheck, ...] = ()
    deep_check: Callable[[Path, Any], Any] | None = None
    unit_cost: Callable[[HomegraspConfig, str, StageInputs], float] | None = None
    description: str = ""


class StageRegistry(Mapping):
    """Stage name -> ``Stage``, in pipeline order: what the engine, the workers, the checker
    and the CLI are handed instead of importing stage modules.

    ``module`` is the import path of a module whose ``REGISTRY`` is this registry (without
    plugin stages): a worker in another process or on another node loads it from there.
    ``plugin_files`` are Python files whose ``STAGES`` (or ``STAGE``) were added.
    """

    def __init__(self, stages: tuple[Stage, ...], module: str, plugin_files: tuple[str, ...] = ()):
        self._stages: dict[str, Stage] = {}
        for st in stages:
            if st.name in self._stages:
                raise ValueError(f"stage {st.name!r} registered twice")
            self._stages[st.name] = st
        self.module = module
        self.plugin_files = plugin_files

    def __getitem__(self, name: str) -> Stage:
        return self._stages[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._stages)

    def __len__(self) -> int:
        return len(self._stages)

    def stage(self, name: str) -> Stage:
        """The stage ``name``; a ``KeyError`` naming the registered stages if there is none."""
        if name not in self._stages:
            raise KeyError(f"unknown stage {name!r}; registered: {', '.join(self._stages)}")
        return self._stages[name]

    def with_plugins(self, files: tuple[str, ...]) -> StageRegistry:
        """This registry plus the stages defined in the Python ``files`` (e.g. test stages); a
        plugin stage of a registered name takes that stage's place."""
        if not files:
            return self
        stages = dict(self._stages)
        for st in load_plugin_stages(files):
            stages[st.name] = st  # a plugin stage replaces a registered one of its name (e.g. a test double)
        return StageRegistry(tuple(stages.values()), self.module, self.plugin_files + tuple(files))


def load_registry(module: str, plugin_files: tuple[str, ...] = ()) -> StageRegistry:
    """The ``REGISTRY`` of the module at import path ``module`` (plus ``plugin_files``)."""
    reg = importlib.import_module(module).REGISTRY
    if not isinstance(reg, StageRegistry):
        raise TypeError(f"{module}.REGISTRY is not a StageRegistry")
    return reg.with_plugins(tuple(plugin_files))


def import_file(path: str, prefix: str):
    """The module of a Python file, imported once per process under ``prefix`` + a hash of
    ``path`` (plugin stages, proposer files). ImportError if it cannot be loaded."""
    name = prefix + hashlib.sha256(path.encode()).hexdigest()[:12]
    module = sys.modules.get(name)
    if module is None:
        spec = importlib.util.spec_from_file_location(name, path)
        if spec is None or spec.loader is None:
            raise ImportError(f"cannot load {path}")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return module


def load_plugin_stages(files: tuple[str, ...]) -> tuple[Stage, ...]:
    """Stages defined in extra Python files (``STAGES`` tuple or ``STAGE``), e.g. test stages."""
    out: list[Stage] = []
    for f in files:
        module = import_file(f, "homegrasp_plugin_")
        out.extend(getattr(module, "STAGES", ()) or (module.STAGE,))
    return tuple(out)
