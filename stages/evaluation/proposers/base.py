"""The grasp-proposer plugin interface of the evaluation harness, and its loader.

A proposer is any object with a method ``propose(obs, rng) -> list[GraspProposal]`` and two
optional flags:

- ``uses_segmentation`` (default False): the trial loop hands it the ground-truth
  segmentation of the view ("grasp guiding", as the thesis did for GPD and GP-net, §5.4);
- ``uses_simulator`` (default False): it may query the simulator (``obs.simulator``): only the
  ``oracle`` upper bound does.

``obs`` is an ``Observation``: the noisy depth image (m, 0 = invalid), the intrinsics K, the
gripper and, if declared, the segmentation. A proposal is a grasp (TCP) pose ``T_cam_grasp``
in the OpenCV camera frame (x closing axis, z approach), an opening width (m) and a quality;
the trial loop executes the one of highest quality. All randomness must come from ``rng``
(the unit's generator), so an evaluation is reproducible.

Loading (``load_proposer(spec, options)``): ``spec`` is a built-in name (``BUILTINS``), a dotted
``package.module:attribute`` or a file ``path/to/file.py:attribute`` (attribute default
``make_proposer``). The attribute is called with ``**options`` and must return a proposer.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from homegrasp.pipeline.stage import import_file
from homegrasp.schemas.gripper import GripperSpec
from homegrasp.schemas.tolerances import PROPOSED_ROTATION_ATOL

BUILTINS = {
    "oracle": "homegrasp.stages.evaluation.proposers.oracle:OracleProposer",
    "antipodal-depth": "homegrasp.stages.evaluation.proposers.antipodal_depth:AntipodalDepthProposer",
    "gpnetplus": "homegrasp.stages.evaluation.proposers.gpnetplus:GPNetPlusProposer",
}
DEFAULT_ATTRIBUTE = "make_proposer"


class ProposerError(ValueError):
    """A proposer cannot be loaded, or returned something that is not a valid proposal."""


@dataclass(frozen=True)
class GraspProposal:
    T_cam_grasp: np.ndarray   # (4, 4) float64, camera frame (OpenCV), m
    width_m: float            # opening (m)
    quality: float            # higher = better; the best is executed


@dataclass(frozen=True)
class Observation:
    depth: np.ndarray                  # (H, W) float32 noisy depth along the optical axis (m), 0 = invalid
    K: np.ndarray                      # (3, 3) float64 pinhole intrinsics (px)
    gripper: GripperSpec               # the hand as boxes (a description's hand: its box envelope)
    segmentation: np.ndarray | None = None  # (H, W) uint16 (0 nothing, 1 floor, 2 furniture, 3+i instance i)
    simulator: Any = None              # ``trial_loop.SimulatorAccess`` for proposers with uses_simulator


class Proposer(Protocol):
    def propose(self, obs: Observation, rng: np.random.Generator) -> list[GraspProposal]: ...


def resolve_attribute(spec: str, default_attribute: str = DEFAULT_ATTRIBUTE) -> tuple[Any, Path | None]:
    """The attribute named by ``spec`` (a built-in name, ``module:attr`` or ``file.py[:attr]``) and the
    plugin file it came from (None for a module)."""
    target = BUILTINS.get(spec, spec)
    head, sep, attr = target.rpartition(":") if ":" in target else (target, "", "")
    if not sep:
        head, attr = target, default_attribute
    if head.endswith(".py"):
        path = Path(head)
        if not path.is_file():
            raise ProposerError(f"proposer file not found: {head}")
        try:
            module = import_file(str(path.resolve()), "homegrasp_proposer_")
        except ImportError as e:
            raise ProposerError(f"cannot load proposer file {head}: {e}") from e
        source: Path | None = path
    else:
        try:
            module = importlib.import_module(head)
        except ImportError as exc:
            raise ProposerError(f"proposer {spec!r}: cannot import module {head!r} ({exc}); built-ins: "
                                f"{', '.join(BUILTINS)}") from None
        source = None
    if not hasattr(module, attr):
        raise ProposerError(f"proposer {spec!r}: {head} has no attribute {attr!r}")
    return getattr(module, attr), source


def load_proposer(spec: str, options: dict[str, Any] | None = None) -> Any:
    """The proposer of ``spec`` built with ``options``; a ``ProposerError`` names what is wrong."""
    factory, _ = resolve_attribute(spec)
    if not callable(factory):
        raise ProposerError(f"proposer {spec!r}: {factory!r} is not callable")
    try:
        proposer = factory(**(options or {}))
    except TypeError as exc:
        raise ProposerError(f"proposer {spec!r}: bad options {sorted(options or {})}: {exc}") from None
    if not callable(getattr(proposer, "propose", None)):
        raise ProposerError(f"proposer {spec!r}: the factory returned {type(proposer).__name__}, which has no "
                            "propose(obs, rng) method")
    return proposer


def proposer_slug(spec: str, options: dict[str, Any] | None = None) -> str:
    """The unit-key prefix of a proposer: the built-in name or a sanitised spec, plus a short
    hash of the options when there are any (``[A-Za-z0-9_-]``)."""
    base = spec if spec in BUILTINS else re.sub(r"[^A-Za-z0-9_-]+", "_", Path(spec).name if ".py" in spec else spec)
    base = base.strip("_")[:40] or "proposer"
    if spec not in BUILTINS:
        base += "-" + hashlib.sha256(spec.encode()).hexdigest()[:8]
    if options:
        base += "-" + hashlib.sha256(json.dumps(options, sort_keys=True).encode()).hexdigest()[:8]
    return base


def _file_digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def proposer_salt(spec: str, options: dict[str, Any] | None = None) -> str:
    """Fingerprint material of a proposer: spec, options, the content of its plugin file and of
    every option naming an existing file (e.g. a checkpoint), so editing one re-runs its trials, and
    the factory's ``version`` where it declares one (a built-in proposer whose behaviour changed)."""
    factory, source = resolve_attribute(spec) if spec.split(":")[0].endswith(".py") or spec in BUILTINS else (None, None)
    files = {}
    if source is not None:
        files["plugin"] = _file_digest(source)
    for key, value in sorted((options or {}).items()):
        if isinstance(value, str) and Path(value).is_file():
            files[key] = _file_digest(Path(value))
    salt: dict[str, Any] = {"spec": spec, "options": options or {}, "files": files}
    version = getattr(factory, "version", None)
    if version is not None:
        salt["version"] = version
    return json.dumps(salt, sort_keys=True)


def validate_proposals(spec: str, proposals: Any) -> list[GraspProposal]:
    """The proposer's return value as a list of proposals; a ``ProposerError`` for anything else
    (not a list, a pose that is not a rigid transform, a non-finite width or quality)."""
    if proposals is None:
        return []
    out = []
    for i, p in enumerate(list(proposals)):
        if not isinstance(p, GraspProposal):
            raise ProposerError(f"proposer {spec!r}: proposal {i} is a {type(p).__name__}, not a GraspProposal")
        T = np.asarray(p.T_cam_grasp, dtype=np.float64)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise ProposerError(f"proposer {spec!r}: proposal {i}: T_cam_grasp must be a finite 4 x 4 matrix")
        R = T[:3, :3]
        if not (np.allclose(R.T @ R, np.eye(3), atol=PROPOSED_ROTATION_ATOL) and np.linalg.det(R) > 0
                and np.allclose(T[3], [0, 0, 0, 1])):
            raise ProposerError(f"proposer {spec!r}: proposal {i}: T_cam_grasp is not a rigid transform")
        if not (np.isfinite(p.width_m) and p.width_m >= 0 and np.isfinite(p.quality)):
            raise ProposerError(f"proposer {spec!r}: proposal {i}: width and quality must be finite (width >= 0)")
        out.append(GraspProposal(T_cam_grasp=T, width_m=float(p.width_m), quality=float(p.quality)))
    return out
