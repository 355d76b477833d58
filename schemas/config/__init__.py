"""The homegrasp configuration: one pydantic model per section, assembled here.

Defaults are SPEC's constants (the thesis configuration). Presets (``presets/*.yaml``)
override a subset; ``load_config`` resolves preset + YAML file + CLI overrides into
one frozen ``HomegraspConfig``. Invalid input raises ``ConfigError`` naming the field.
"""

from __future__ import annotations

import hashlib
import json
from importlib import resources
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError, field_validator

from ..gripper import GRIPPER_PRESETS, ROBOT_GRIPPER_PRESETS, GripperSpec, RobotGripperSpec
from .balance import BalanceConfig
from .base import Section
from .engine import EngineConfig, StoreConfig
from .evaluation import EvaluationConfig
from .furniture import FurnitureConfig
from .grasps import GraspSamplingConfig
from .objects import ObjectsConfig
from .run import SPLITS, RunConfig
from .scenes import ScenesConfig
from .tabletop import TabletopConfig

__all__ = ["HomegraspConfig", "ConfigError", "load_config", "list_presets", "SPLITS", "section_fingerprint"]


class ConfigError(ValueError):
    """Invalid configuration; the message names each offending field."""


class HomegraspConfig(Section):
    run: RunConfig = RunConfig()
    engine: EngineConfig = EngineConfig()
    store: StoreConfig = StoreConfig()
    gripper: GripperSpec = GRIPPER_PRESETS["pal"]
    objects: ObjectsConfig = ObjectsConfig()
    grasps: GraspSamplingConfig = GraspSamplingConfig()
    furniture: FurnitureConfig = FurnitureConfig()
    scenes: ScenesConfig = ScenesConfig()
    balance: BalanceConfig = BalanceConfig()
    tabletop: TabletopConfig | None = None  # set: scenes.simulate builds tabletop scenes (SPEC §9)
    evaluation: EvaluationConfig = EvaluationConfig()

    @field_validator("gripper", mode="before")
    @classmethod
    def _gripper_preset(cls, value: Any) -> Any:
        named = value if isinstance(value, str) else value.get("preset") if isinstance(value, dict) else None
        if named in ROBOT_GRIPPER_PRESETS or (isinstance(value, dict) and "urdf" in value) \
                or isinstance(value, RobotGripperSpec):
            raise ValueError("a gripper from a robot description (schemas.gripper.RobotGripperSpec, e.g. "
                             f"{sorted(ROBOT_GRIPPER_PRESETS)}) is read by stages.sim.gripper_model but not yet "
                             f"used by the pipeline stages; allowed here: {sorted(GRIPPER_PRESETS)}")
        if isinstance(value, str):
            if value not in GRIPPER_PRESETS:
                raise ValueError(f"unknown gripper preset {value!r}; allowed: {sorted(GRIPPER_PRESETS)}")
            return GRIPPER_PRESETS[value]
        if isinstance(value, dict) and "preset" in value:
            base = GRIPPER_PRESETS.get(value["preset"])
            if base is None:
                raise ValueError(f"unknown gripper preset {value['preset']!r}; allowed: {sorted(GRIPPER_PRESETS)}")
            rest = {k: v for k, v in value.items() if k != "preset"}
            return base.model_copy(update=rest) if rest else base
        return value

    def section(self, dotted: str) -> Any:
        node: Any = self
        for part in dotted.split("."):
            node = getattr(node, part)
        return node

    def to_json(self) -> str:
        return json.dumps(self.model_dump(mode="json"), sort_keys=True)


def section_fingerprint(config: HomegraspConfig, sections: tuple[str, ...]) -> str:
    """Stable sha256 of the named config sections (dotted paths).

    An entry ``"!a.b"`` removes field ``b`` of section ``a`` from what is hashed: a
    field that only decides *which* units exist (e.g. ``scenes.scenes_per_split``)
    must not invalidate the units that already exist.
    """
    payload: dict[str, Any] = {}
    for name in sorted(s for s in sections if not s.startswith("!")):
        value = config.section(name)
        payload[name] = value.model_dump(mode="json") if isinstance(value, Section | GripperSpec) else value
    for excluded in (s[1:] for s in sections if s.startswith("!")):
        for name, value in payload.items():
            if excluded.startswith(name + ".") and isinstance(value, dict):
                node = value
                parts = excluded[len(name) + 1:].split(".")
                for part in parts[:-1]:
                    node = node.get(part, {})
                node.pop(parts[-1], None)
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def list_presets() -> list[str]:
    root = resources.files("homegrasp.schemas") / "presets"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".yaml"))


def _preset_data(name: str) -> dict:
    path = resources.files("homegrasp.schemas") / "presets" / f"{name}.yaml"
    if not path.is_file():
        raise ConfigError(f"unknown preset {name!r}; allowed: {list_presets()}")
    return yaml.safe_load(path.read_text()) or {}


def _deep_merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = value
    return out


def _format_error(err: ValidationError) -> str:
    lines = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"]) or "<root>"
        lines.append(f"  {loc}: {e['msg']} (got {e.get('input')!r})")
    return "invalid configuration:\n" + "\n".join(lines)


def load_config(preset: str | None = "default", file: str | Path | None = None,
                overrides: dict | None = None) -> HomegraspConfig:
    """Resolve ``preset`` + YAML ``file`` + ``overrides`` (nested dict) into a config."""
    data: dict = _preset_data(preset) if preset else {}
    if file is not None:
        path = Path(file)
        if not path.is_file():
            raise ConfigError(f"config file not found: {path}")
        try:
            loaded = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError as exc:
            raise ConfigError(f"config file {path} is not valid YAML: {exc}") from exc
        if not isinstance(loaded, dict):
            raise ConfigError(f"config file {path} must hold a mapping, not {type(loaded).__name__}")
        data = _deep_merge(data, loaded)
    if overrides:
        data = _deep_merge(data, overrides)
    try:
        return HomegraspConfig.model_validate(data)
    except ValidationError as err:
        raise ConfigError(_format_error(err)) from None


def config_from_json(text: str) -> HomegraspConfig:
    return HomegraspConfig.model_validate_json(text)
