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

from ..gripper import GRIPPER_PRESETS, GripperSpec, RobotGripperSpec, gripper_from_config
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
    gripper: GripperSpec | RobotGripperSpec = GRIPPER_PRESETS["pal"]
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
        """A box preset name, a robot-description preset (``pal-urdf``, ``robotiq-2f85``),
        ``{preset: NAME, field: value}``, ``{urdf: ..., ...}`` or a box gripper's fields
        (``schemas.gripper.gripper_from_config``)."""
        return gripper_from_config(value)

    def section(self, dotted: str) -> Any:
        node: Any = self
        for part in dotted.split("."):
            node = getattr(node, part)
        return node

    def to_json(self) -> str:
        return json.dumps(self.model_dump(mode="json"), sort_keys=True)


def section_fingerprint(config: HomegraspConfig, sections: tuple[str, ...],
                        replace: dict[str, Any] | None = None) -> str:
    """Stable sha256 of the named config sections (dotted paths).

    ``replace``: {section: JSON value} hashed instead of a section's fields (the engine passes
    a robot gripper's identity: its description's content, not the folder it was found in).

    An entry ``"!a.b"`` removes field ``b`` of section ``a`` from what is hashed: a
    field that only decides *which* units exist (e.g. ``scenes.scenes_per_split``)
    must not invalidate the units that already exist.
    """
    payload: dict[str, Any] = {}
    for name in sorted(s for s in sections if not s.startswith("!")):
        value = config.section(name)
        if replace is not None and name in replace:
            payload[name] = replace[name]
        else:
            payload[name] = value.model_dump(mode="json") if isinstance(value, Section | GripperSpec | RobotGripperSpec) \
                else value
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
