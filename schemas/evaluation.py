"""Records of the evaluation harness (SPEC §10): evaluation scenes, attempt logs, reports.

Files (all JSON, written by ``pipeline/io/evaluation.py``)::

    <root>/evaluation.scenes/<scene key>/scene.json         EvalScene
    <root>/evaluation.scenes/<scene key>/plane.urdf         tabletop only: the empty "furniture"
    <root>/evaluation.trials/<proposer>.<scene key>/trials.json   TrialLog
    <report dir>/report.json, per_scene.csv, per_object.csv, *.png    EvalReport (``homegrasp evaluate-report``)

Frames: world z up (m); ``T_world_obj`` is the pose of the object frame (schemas.conventions);
camera poses ``T_world_cam`` in the OpenCV camera frame; proposals ``T_cam_grasp`` in the
camera frame (grasp frame: x closing axis, z approach). Matrices are nested lists (4 x 4).
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from .outcomes import OUTCOME_NAMES
from .shard import OmitsEmptyRedraws, Removal, SceneDraw

EVAL_SCHEMA_VERSION = "1"

StopReason = Literal["cleared", "consecutive_failures", "nothing_proposed", "attempt_limit", "no_objects"]


class _Record(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class EvalObject(_Record):
    """One settled object instance of an evaluation scene (instance i -> segmentation 3 + i)."""

    instance: int = Field(ge=0)
    object_id: str
    scale: float = Field(gt=0.0, description="Drop-time scale s.")
    T_world_obj: list[list[float]] = Field(description="4 x 4 settled pose of the object frame (world, m).")
    workspace_index: int
    workspace_height_m: float = Field(description="Height of the workspace the object was dropped on (world z, m).")


class EvalScene(_Record, OmitsEmptyRedraws):
    """One evaluation scene (one ``evaluation.scenes`` unit); ``failed`` names why it could not be built."""

    schema_version: str = EVAL_SCHEMA_VERSION
    scene_id: str
    setup: Literal["tabletop", "domestic"]
    split: str = Field(description="Object split drawn from (train | val | test | all).")
    furniture_id: str = Field(description="Furniture unit key (domestic) or 'plane' (tabletop).")
    seed_entropy: list[int]
    n_objects_requested: int
    objects: list[EvalObject]
    removals: list[Removal] = []
    workspace_center: list[float] = Field(default_factory=lambda: [0.0, 0.0, 0.0],
                                          description="Tabletop: centre of the square workspace (world, m).")
    failed: str | None = None
    redraws: list[SceneDraw] = Field([], description="The earlier draws whose drop left no object, in order "
                                                     "(empty: the scene's first draw built it).")


class Proposal(_Record):
    """One grasp proposal as the proposer returned it (camera frame)."""

    T_cam_grasp: list[list[float]] = Field(description="4 x 4 grasp (TCP) pose in the camera frame (m).")
    width_m: float = Field(ge=0.0, description="Proposed opening (informative: the gripper closes with the force limit).")
    quality: float = Field(description="Proposer's score; the highest is executed.")


class Attempt(_Record):
    """One trial: one rendered view, the executed (best) proposal and its outcome."""

    index: int = Field(ge=0)
    T_world_cam: list[list[float]]
    visible_instances: list[int] = Field(description="Instances with at least min_visible_pixels pixels in the view.")
    n_proposals: int = Field(ge=0)
    proposal: Proposal | None = Field(None, description="The executed proposal (None: nothing proposed, no attempt).")
    target_instance: int | None = Field(None, description="Instance nearest to the proposed TCP (whose lift is judged).")
    target_object_id: str | None = None
    outcome: int | None = Field(None, description="schemas.outcomes.Outcome code (0 = success).")
    outcome_name: str | None = None
    fell_instances: list[int] = Field(default_factory=list,
                                      description="Instances that left their workspace while the rest settled after a removal.")


class TrialLog(_Record):
    """Every trial of one proposer on one evaluation scene (one ``evaluation.trials`` unit)."""

    schema_version: str = EVAL_SCHEMA_VERSION
    scene_id: str
    setup: Literal["tabletop", "domestic"]
    proposer: str = Field(description="Proposer spec as configured (e.g. 'oracle', 'pkg.mod:make').")
    proposer_slug: str
    object_ids: list[str] = Field(description="Object id per instance of the scene.")
    attempts: list[Attempt]
    visible_ever: list[int] = Field(description="Instances visible in at least one view of the trial loop.")
    cleared: list[int] = Field(description="Instances lifted and removed.")
    fell: list[int] = Field(default_factory=list, description="Instances that fell off while the scene settled.")
    stop_reason: StopReason


# ---------------------------------------------------------------- the report
class Estimate(_Record):
    """A metric with its bootstrap confidence interval (resampling scenes)."""

    value: float | None = Field(description="None when undefined (e.g. GSR without attempts).")
    ci_low: float | None = None
    ci_high: float | None = None


class Metrics(_Record):
    """Aggregate metrics of a set of scenes (SPEC §10)."""

    scenes: int
    objects: int
    visible_objects: int
    attempts: int
    successes: int
    cleared: int
    gsr: Estimate = Field(description="Successful / attempted grasps.")
    cr: Estimate = Field(description="Objects cleared / objects in the scenes.")
    vcr: Estimate = Field(description="Objects cleared / objects visible at least once.")
    fitness: Estimate = Field(description="Gamma = (GSR + VCR) / 2.")
    failure_shares: dict[str, float] = Field(description="Share of the failed attempts by outcome name.")
    attempt_shares: dict[str, float] = Field(
        default_factory=dict, description="Share of all attempts by outcome name, success included (as thesis Fig. 5.15).")
    stop_reasons: dict[str, int]
    cpu_s_per_attempt: float | None = Field(
        None, description="Process CPU seconds of the trial loops (render, noise, proposer, execution, settling) per "
                          "executed attempt, from the units' done records (timings stay out of the unit outputs).")
    cpu_s_proposer_per_attempt: float | None = None


class SceneMetrics(_Record):
    scene_id: str
    setup: str
    furniture_id: str
    n_objects: int
    visible: int
    attempts: int
    successes: int
    cleared: int
    gsr: float | None
    cr: float
    vcr: float | None
    stop_reason: str


class ObjectMetrics(_Record):
    object_id: str
    instances: int = Field(description="Instances of the object over all scenes.")
    visible: int
    attempts: int = Field(description="Attempts targeting an instance of it.")
    successes: int
    cleared: int
    gsr: float | None
    cr: float
    complexity: int | None = None
    difficulty: float | None = None


class GridCell(_Record):
    complexity: int
    difficulty_bin: int
    objects: int
    attempts: int
    gsr: float | None
    cr: float | None


class EvalReport(_Record):
    schema_version: str = EVAL_SCHEMA_VERSION
    proposer: str
    setup: str
    overall: Metrics
    by_group: dict[str, Metrics] = Field(default_factory=dict,
                                         description="Per scene group: n=<objects> (tabletop) or table/shelf (domestic).")
    per_scene: list[SceneMetrics]
    per_object: list[ObjectMetrics]
    egad_grid: list[GridCell] = Field(default_factory=list,
                                      description="7 x 7 shape complexity x grasp difficulty (when the set has both).")
    bootstrap_samples: int
    confidence: float


def outcome_name(code: int) -> str:
    return OUTCOME_NAMES.get(int(code), f"code_{int(code)}")
