"""The trial loop on real evaluation scenes (pybullet, the dataset's grasp tester): stop rules,
grasp guiding, invalid proposals, and the oracle's frames checked against the rendered image.

Objects: pybullet_data's duck, teddy and jenga (scanned / asymmetric meshes with their own
V-HACD pieces, so no CoACD run), tabletop scenes of 1 and 3 objects at the tiny resolution.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from homegrasp.pipeline.io.evaluation import read_eval_scene, read_trials
from homegrasp.pipeline.store import open_store
from homegrasp.schemas.config import load_config
from homegrasp.schemas.conventions import invert_transform, project
from homegrasp.schemas.outcomes import SEG_FIRST_OBJECT, Outcome
from homegrasp.stages.evaluation.eval_scenes import plane_model
from homegrasp.stages.evaluation.proposers.base import proposer_slug
from homegrasp.stages.scenes.rendering import render
from homegrasp.stages.scenes.scene_drop import DropWorld

from stage_runs import run_stages_for_test

PLUGIN = Path(__file__).resolve().parent / "eval_proposers.py"
UPSTREAM = ["objects.prepare", "objects.grasps", "furniture.annotate", "evaluation.scenes"]


def _config(proposer: str = "oracle", **evaluation):
    ev = {"setup": "tabletop", "n_scenes": 2, "object_split": "all", "objects_per_scene": [1, 3],
          "proposer": proposer, **evaluation}
    # the meshes keep their shipped pieces (coacd_refine: []): the hull refinement has tests of its own
    return load_config("tiny", overrides={"objects": {"sets": ["pybullet-household"], "max_per_set": 3,
                                                      "coacd_refine": []},
                                          "grasps": {"target_count": 30}, "furniture": {"n_tables": 1, "n_shelves": 0},
                                          "evaluation": ev})


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    r = tmp_path_factory.mktemp("eval") / "root"
    report = run_stages_for_test(r, _config(), stages=UPSTREAM)
    assert report.failed == 0
    return r


def _trials(root: Path, cfg) -> dict[str, object]:
    rep = run_stages_for_test(root, cfg, stages=["evaluation.trials"])
    store = open_store(root)
    slug = proposer_slug(cfg.evaluation.proposer, cfg.evaluation.proposer_options)
    return {k.split(".", 1)[1] if "." in k else k: read_trials(store.unit_dir("evaluation.trials", k))
            for k in store.committed_keys("evaluation.trials") if k.rpartition(".")[0] == slug} | {"_report": rep}


def test_scenes_are_piles_inside_the_square(root):
    store = open_store(root)
    scenes = [read_eval_scene(store.unit_dir("evaluation.scenes", k)) for k in store.committed_keys("evaluation.scenes")]
    assert [s.n_objects_requested for s in scenes] == [1, 3]
    for s in scenes:
        assert s.setup == "tabletop" and s.furniture_id == "plane" and 1 <= len(s.objects) <= s.n_objects_requested
        for o in s.objects:
            T = np.asarray(o.T_world_obj)
            assert np.all(np.abs(T[:2, 3]) <= 0.15 + 0.05) and 0.0 < T[2, 3] < 0.2  # square + margin
            assert 0.8 <= o.scale <= 1.2


@pytest.mark.slow
def test_consecutive_failures_stop_a_tabletop_scene_after_2_and_a_configured_limit_after_5(root):
    logs = _trials(root, _config(f"{PLUGIN}:far_away"))
    for key in ("scene-00000", "scene-00001"):
        log = logs[key]
        assert [a.outcome for a in log.attempts] == [Outcome.FAILED_TO_GRASP] * 2
        assert log.stop_reason == "consecutive_failures" and log.cleared == []
        assert log.visible_ever  # the objects were seen
    five = _trials(root, _config(f"{PLUGIN}:far_away", max_consecutive_failures=5))
    assert len(five["scene-00001"].attempts) == 5 and five["scene-00001"].stop_reason == "consecutive_failures"
    # the 1-object scene hits the safety bound first: max_attempts_per_object (4) x 1 object
    assert len(five["scene-00000"].attempts) == 4 and five["scene-00000"].stop_reason == "attempt_limit"


def test_nothing_proposed_stops_and_guided_proposers_get_the_segmentation(root):
    logs = _trials(root, _config(f"{PLUGIN}:nothing"))
    log = logs["scene-00001"]
    assert len(log.attempts) == 1 and log.attempts[0].proposal is None and log.attempts[0].outcome is None
    assert log.stop_reason == "nothing_proposed"
    guided = _trials(root, _config(f"{PLUGIN}:guided"))   # raises inside without the segmentation
    assert guided["_report"].failed == 0 and guided["scene-00000"].stop_reason == "nothing_proposed"


def test_an_invalid_proposal_fails_the_unit_with_the_reason(root):
    cfg = _config(f"{PLUGIN}:sheared")
    rep = run_stages_for_test(root, cfg.model_copy(update={"engine": cfg.engine.model_copy(update={"max_attempts": 1})}),
                              stages=["evaluation.trials"])
    assert rep.failed == 2
    failures = open_store(root).failures("evaluation.trials")
    assert any("not a rigid transform" in f.message for f in failures.values())


@pytest.mark.slow
def test_oracle_clears_and_its_grasps_are_where_the_image_shows_the_target(root):
    logs = _trials(root, _config("oracle"))
    store = open_store(root)
    cfg = _config()
    for key in ("scene-00000", "scene-00001"):
        log = logs[key]
        assert log.attempts and all(a.outcome == Outcome.SUCCESS for a in log.attempts if a.outcome is not None)
        assert log.stop_reason in ("cleared", "nothing_proposed")
        if log.stop_reason == "cleared":
            assert sorted(log.cleared) == list(range(len(log.object_ids)))
    # The first attempt of each scene sees the scene as stored: render that view again and check that
    # the executed grasp's TCP projects onto the target's pixels, behind its visible surface.
    checked = 0
    for key in ("scene-00000", "scene-00001"):
        sdir = store.unit_dir("evaluation.scenes", key)
        scene = read_eval_scene(sdir)
        a = logs[key].attempts[0]
        T_world_cam = np.asarray(a.T_world_cam)
        with DropWorld(plane_model(sdir), cfg.scenes.drop) as dw:
            bodies = {}
            for o in scene.objects:
                urdf = store.unit_dir("objects.prepare", o.object_id) / "object.urdf"
                bodies[o.instance] = dw.world.load_object(urdf, np.asarray(o.T_world_obj), o.scale)
            depth, seg = render(dw.world, T_world_cam, cfg.scenes.render, dw.segment_of_body(bodies))
        tcp_cam = np.asarray(a.proposal.T_cam_grasp)[:3, 3]
        assert np.allclose(invert_transform(T_world_cam)[:3, :3] @ (T_world_cam[:3, :3] @ tcp_cam), tcp_cam)
        u, v = np.round(project(tcp_cam, np.asarray(_K(cfg)))).astype(int)
        h, w = seg.shape
        assert 0 <= u < w and 0 <= v < h
        window = seg[max(0, v - 1):v + 2, max(0, u - 1):u + 2]
        assert (window == SEG_FIRST_OBJECT + a.target_instance).any(), (key, np.unique(window))
        surface = depth[max(0, v - 1):v + 2, max(0, u - 1):u + 2][window == SEG_FIRST_OBJECT + a.target_instance]
        assert np.all(surface < tcp_cam[2] + 0.005) and np.all(surface > tcp_cam[2] - 0.08)
        checked += 1
    assert checked == 2


def _K(cfg):
    from homegrasp.stages.scenes.rendering import intrinsics

    return intrinsics(cfg.scenes.render)


def test_check_validates_evaluation_units(root, tmp_path):
    import shutil

    from homegrasp.pipeline.check import check_path
    from homegrasp.registry import REGISTRY

    _trials(root, _config(f"{PLUGIN}:nothing"))
    assert check_path(root, REGISTRY).violations == []
    bad = tmp_path / "bad"
    shutil.copytree(root, bad)
    key = next(k for k in open_store(bad).committed_keys("evaluation.trials"))
    path = open_store(bad).unit_dir("evaluation.trials", key) / "trials.json"
    log = read_trials(path.parent)
    path.write_text(log.model_copy(update={"cleared": [0]}).model_dump_json())
    scene = open_store(bad).unit_dir("evaluation.scenes", "scene-00000") / "scene.json"
    scene.write_text(scene.read_text().replace('"instance": 0', '"instance": 4'))
    messages = [v.message for v in check_path(bad, REGISTRY).violations]
    assert any("cleared instances are not the targets" in m for m in messages)
    assert any("instances are not numbered" in m for m in messages)
    assert sum("digest mismatch" in m for m in messages) == 2
