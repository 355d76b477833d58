"""The evaluation report of a root: read the committed trials, compute the metrics, write
``report.json`` (one ``EvalReport`` per proposer), ``summary.csv`` and per-scene and per-object CSV
tables (the ``evaluate-report`` command adds the figures).

Groups: tabletop scenes by the number of objects requested (``n=1``, ``n=5``), domestic scenes
by the furniture's category (table / shelf), as the thesis' tables 5.1-5.3 report them.
``EVALUATION`` is what ``homegrasp.registry`` hands the ``evaluate`` commands.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from homegrasp.pipeline.io.evaluation import (
    read_eval_scene,
    read_trials,
    write_dict_rows,
    write_eval_reports,
    write_rows_csv,
)
from homegrasp.pipeline.io.furniture import read_annotation
from homegrasp.pipeline.io.objects import read_grasps, read_object
from homegrasp.pipeline.store import open_store
from homegrasp.schemas.config import HomegraspConfig
from homegrasp.schemas.evaluation import EvalReport, Metrics, TrialLog

from .eval_scenes import NAME as SCENES_STAGE
from .metrics import build_report
from .proposers.base import load_proposer, proposer_slug
from .trials import NAME as TRIALS_STAGE
from .trials import split_key

OBJECTS_STAGE = "objects.prepare"
GRASPS_STAGE = "objects.grasps"
FURNITURE_STAGE = "furniture.annotate"


def committed_trials(root: Path) -> tuple[dict[str, list[TrialLog]], dict[str, dict[str, tuple[float, float]]]]:
    """Committed trial logs of ``root`` by proposer slug (sorted by scene), and per slug the CPU
    seconds of each scene's trial loop from its done record: scene id -> (total, proposer)."""
    store = open_store(root)
    out: dict[str, list[TrialLog]] = {}
    cpu: dict[str, dict[str, tuple[float, float]]] = {}
    for key, rec in store.done_records(TRIALS_STAGE).items():
        slug, scene = split_key(key)
        out.setdefault(slug, []).append(read_trials(store.unit_dir(TRIALS_STAGE, key)))
        c = rec.counters
        cpu.setdefault(slug, {})[scene] = (c.get("cpu_s.trial", 0.0) + c.get("cpu_s.proposer", 0.0),
                                           c.get("cpu_s.proposer", 0.0))
    return {k: sorted(v, key=lambda g: g.scene_id) for k, v in sorted(out.items())}, cpu


def _scene_context(root: Path) -> tuple[dict[str, str], dict[str, str]]:
    """(scene id -> group, scene id -> furniture id) of the committed evaluation scenes."""
    store = open_store(root)
    category: dict[str, str] = {}
    for key in store.committed_keys(FURNITURE_STAGE):
        category[key] = read_annotation(store.unit_dir(FURNITURE_STAGE, key)).category
    groups, furniture = {}, {}
    for key in store.committed_keys(SCENES_STAGE):
        s = read_eval_scene(store.unit_dir(SCENES_STAGE, key))
        furniture[s.scene_id] = s.furniture_id
        groups[s.scene_id] = f"n={s.n_objects_requested}" if s.setup == "tabletop" else category.get(s.furniture_id,
                                                                                                       "unknown")
    return groups, furniture


def _object_info(root: Path) -> dict[str, tuple[int | None, float | None]]:
    """Object id -> (EGAD shape complexity of objects.prepare, grasp difficulty of objects.grasps)."""
    store = open_store(root)
    graspable = set(store.committed_keys(GRASPS_STAGE))
    out: dict[str, tuple[int | None, float | None]] = {}
    for key in store.committed_keys(OBJECTS_STAGE):
        rec = read_object(store.unit_dir(OBJECTS_STAGE, key))
        difficulty = rec.difficulty
        if difficulty is None and key in graspable:
            difficulty = read_grasps(store.unit_dir(GRASPS_STAGE, key)).summary.difficulty
        out[rec.id] = (rec.complexity, difficulty)
    return out


def evaluation_reports(root: Path, config: HomegraspConfig) -> dict[str, EvalReport]:
    """One report per proposer slug with committed trials in ``root``."""
    ev = config.evaluation
    groups, furniture = _scene_context(root)
    info = _object_info(root)
    out = {}
    logs_by_slug, cpu = committed_trials(root)
    for slug, logs in logs_by_slug.items():
        setup = logs[0].setup if logs else ev.setup
        out[slug] = build_report(logs, logs[0].proposer, setup, groups, furniture, info, ev.bootstrap_samples,
                                 ev.confidence, ev.report_seed, cpu.get(slug))
    return out


def summary_row(slug: str, group: str, m: Metrics) -> dict[str, object]:
    row: dict[str, object] = {"proposer": slug, "group": group, "scenes": m.scenes, "objects": m.objects,
                              "visible": m.visible_objects, "attempts": m.attempts, "successes": m.successes,
                              "cleared": m.cleared}
    for n in ("gsr", "cr", "vcr", "fitness"):
        e = getattr(m, n)
        row[n], row[f"{n}_ci_low"], row[f"{n}_ci_high"] = e.value, e.ci_low, e.ci_high
    row["cpu_s_per_attempt"] = m.cpu_s_per_attempt
    return row


def write_reports(root: Path, out_dir: Path, config: HomegraspConfig) -> dict[str, EvalReport]:
    """Compute every proposer's report of ``root`` and write its JSON and CSV files to ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    reports = evaluation_reports(root, config)
    write_eval_reports(out_dir, reports)
    rows = []
    for slug, rep in reports.items():
        rows.append(summary_row(slug, "all", rep.overall))
        rows += [summary_row(slug, g, m) for g, m in rep.by_group.items()]
        write_rows_csv(out_dir / f"per_scene.{slug}.csv", rep.per_scene)
        write_rows_csv(out_dir / f"per_object.{slug}.csv", rep.per_object)
    write_dict_rows(out_dir / "summary.csv", rows)
    return reports


@dataclass(frozen=True)
class EvaluationTools:
    """What the ``evaluate`` commands need from this family (handed over by ``homegrasp.registry``)."""

    write_reports = staticmethod(write_reports)
    load_proposer = staticmethod(load_proposer)
    proposer_slug = staticmethod(proposer_slug)
    trials_stage: str = TRIALS_STAGE


EVALUATION = EvaluationTools()
