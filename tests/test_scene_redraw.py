"""A drop that leaves nothing is re-drawn (issue 21, item 6), with real pybullet drops.

- First drop forced empty (its workspace sampler puts every object beside the table, so
  each falls off): the scene is drawn again with its own generator, built, and both
  draws are recorded; the recorded generator rebuilds the same scene alone.
- Every draw empty: the scene fails after ``scenes.drop_redraws`` re-draws, each recorded.
- A scene whose first draw builds is written byte-for-byte as before (no ``redraws`` key).
- ``scenes.drop_redraws`` at its default keeps the units' fingerprints; another value
  changes them.
- The evaluation harness's scenes (``evaluation.scenes``) are re-drawn the same way.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from test_scenes_stage import _context, _inputs, _site

from homegrasp.pipeline.engine import Planner
from homegrasp.pipeline.io.shards import open_shard, read_shard_attrs, write_shard
from homegrasp.pipeline.seeding import derive_entropy
from homegrasp.pipeline.stage import UnitRejected
from homegrasp.pipeline.store import open_store
from homegrasp.registry import REGISTRY
from homegrasp.schemas.config import load_config
from homegrasp.schemas.shard import SceneDraw, SceneRecord, ShardAttrs
from homegrasp.stages.evaluation.eval_scenes import drop_eval_scene
from homegrasp.stages.evaluation.eval_scenes import unit_salts as eval_unit_salts
from homegrasp.stages.scenes.rendering import intrinsics
from homegrasp.stages.scenes.scene_simulation import NAME, build_scene, shard_arrays

SCENE = "train-000000"


def _beside_the_table(r: np.random.Generator):
    """A drop position 0.2 m beyond the table's edge: the object falls to the floor."""
    return 0, np.array([0.6, r.uniform(-0.1, 0.1), 0.7])


def test_an_empty_first_drop_is_redrawn_and_recorded(tmp_path):
    config = load_config("tiny")
    ctx = _context(tmp_path, config)
    site = _site(tmp_path)
    first = np.random.default_rng(0)
    # Only the first draw's generator drops beside the table; re-draws use the real workspace.
    forced = replace(site, sample_position=lambda r: _beside_the_table(r) if r is first else site.sample_position(r))
    out = build_scene(ctx, SCENE, "train", [1, 2], forced, _inputs(tmp_path), first)
    rec = out.record
    assert out.depth_clean and rec.object_ids, rec.notes
    assert len(rec.redraws) == 1 and ctx.counters["scenes.redraws"] == 1
    draw0 = rec.redraws[0]
    assert draw0.draw == 0 and draw0.seed_entropy == [1, 2] and draw0.n_objects_requested >= 1
    assert draw0.removals and all(r.reason == "left_workspace" for r in draw0.removals)
    redraw = derive_entropy(ctx.seed_entropy, SCENE, "redraw", 1)
    assert rec.seed_entropy == [int(w) for w in redraw]
    assert not any(n.startswith("failed") for n in rec.notes)

    # The recorded generator reproduces the built scene alone (its first draw builds it).
    again = build_scene(ctx, SCENE, "train", rec.seed_entropy, site, _inputs(tmp_path),
                        ctx.child_rng(SCENE, "redraw", 1))
    assert not again.record.redraws and again.record.object_ids == rec.object_ids
    assert np.array_equal(again.object_pose, out.object_pose)
    assert all(np.array_equal(a, b) for a, b in zip(again.depth_noisy, out.depth_noisy, strict=True))

    # The draws survive the shard round trip.
    cfg = config.scenes.render
    attrs = ShardAttrs(schema_version="1", unit_key=ctx.key, scenes=[rec], image_width=cfg.width,
                       image_height=cfg.height)
    write_shard(tmp_path / "shard", shard_arrays([out], intrinsics(cfg), cfg.height, cfg.width), attrs, config.store)
    back = read_shard_attrs(open_shard(tmp_path / "shard")).scenes[0]
    assert back.redraws == rec.redraws and back == rec


def test_a_scene_whose_every_drop_is_empty_fails_after_the_bounded_redraws(tmp_path):
    config = load_config("tiny", overrides={"scenes": {"drop_redraws": 2}})
    ctx = _context(tmp_path, config)
    off = replace(_site(tmp_path), sample_position=_beside_the_table)
    out = build_scene(ctx, SCENE, "train", [1], off, _inputs(tmp_path), np.random.default_rng(0))
    assert not out.depth_clean and out.record.notes[-1] == "failed: every dropped object was removed"
    assert [d.draw for d in out.record.redraws] == [0, 1]
    assert out.record.redraws[0].seed_entropy == [1]
    assert out.record.redraws[1].seed_entropy == [int(w) for w in derive_entropy(ctx.seed_entropy, SCENE, "redraw", 1)]
    assert out.record.seed_entropy == [int(w) for w in derive_entropy(ctx.seed_entropy, SCENE, "redraw", 2)]
    assert ctx.counters["scenes.redraws"] == 2
    # drop_redraws = 0: the first empty drop fails the scene, as before re-draws existed.
    none = load_config("tiny", overrides={"scenes": {"drop_redraws": 0}})
    ctx0 = _context(tmp_path, none)
    out0 = build_scene(ctx0, SCENE, "train", [1], off, _inputs(tmp_path), np.random.default_rng(0))
    assert not out0.depth_clean and not out0.record.redraws and "scenes.redraws" not in ctx0.counters


def test_a_scene_record_without_redraws_is_written_as_before():
    rec = SceneRecord(scene_id="s", split="train", furniture_id="f", seed_entropy=[1], object_ids=["a"],
                      n_objects_requested=1)
    dumped = rec.model_dump(mode="json")
    assert "redraws" not in dumped and SceneRecord.model_validate(dumped) == rec
    # The bytes of the shard attributes are those of a record from before the field existed.
    assert json.dumps(dumped, sort_keys=True) == json.dumps(
        {"scene_id": "s", "split": "train", "furniture_id": "f", "seed_entropy": [1], "object_ids": ["a"],
         "n_objects_requested": 1, "removals": [], "n_images_rejected": 0, "notes": []}, sort_keys=True)
    drawn = rec.model_copy(update={"redraws": [SceneDraw(draw=0, seed_entropy=[1], n_objects_requested=2,
                                                         removals=[])]})
    assert drawn.model_dump(mode="json")["redraws"][0]["n_objects_requested"] == 2


def test_drop_redraws_at_its_default_keeps_the_unit_fingerprints(tmp_path):
    store = open_store(tmp_path / "root")

    def expected(config) -> dict[str, str]:
        return Planner(config, store, REGISTRY).plan(NAME).expected

    default = expected(load_config("tiny"))
    assert expected(load_config("tiny", overrides={"scenes": {"drop_redraws": 3}})) == default
    other = expected(load_config("tiny", overrides={"scenes": {"drop_redraws": 5}}))
    assert other.keys() == default.keys() and all(other[k] != default[k] for k in default)


def test_an_empty_first_drop_of_an_evaluation_scene_is_redrawn_and_recorded(tmp_path):
    config = load_config("tiny", overrides={"evaluation": {"setup": "domestic"}})
    ctx = _context(tmp_path, config, key="scene-00000")
    site, first = _site(tmp_path), ctx.rng

    def forced(r: np.random.Generator):  # only the first draw's generator drops beside the table
        return _beside_the_table(r) if r is first else site.sample_position(r)

    args = (site.model, "test-table", 2.0, _inputs(tmp_path).objects)
    rest = (site.contains, config.scenes.drop, {0: 0.72}, np.zeros(3))
    scene = drop_eval_scene(ctx, *args, forced, *rest, first)
    assert scene.objects and len(scene.redraws) == 1 and ctx.counters["scenes.redraws"] == 1
    assert scene.redraws[0].draw == 0 and scene.redraws[0].seed_entropy == [int(w) for w in ctx.seed_entropy]
    assert all(r.reason == "left_workspace" for r in scene.redraws[0].removals)
    assert scene.seed_entropy == [int(w) for w in derive_entropy(ctx.seed_entropy, "scene-00000", "redraw", 1)]
    # the recorded generator rebuilds the same scene by its first draw
    again = drop_eval_scene(_context(tmp_path, config, key="scene-00000"), *args, site.sample_position, *rest,
                            ctx.child_rng("scene-00000", "redraw", 1))
    assert not again.redraws and [o.T_world_obj for o in again.objects] == [o.T_world_obj for o in scene.objects]
    assert "redraws" not in again.model_dump(mode="json") and "redraws" in scene.model_dump(mode="json")
    # every draw empty: the unit is rejected after the bounded re-draws, with the reasons
    with pytest.raises(UnitRejected, match=r"every dropped object was removed in 4 draw\(s\) \(left_workspace\)"):
        drop_eval_scene(_context(tmp_path, config, key="scene-00000"), *args, _beside_the_table, *rest,
                        np.random.default_rng(0))
    # the default keeps the stage's fingerprints, another count changes them
    assert eval_unit_salts(config) == {}
    assert eval_unit_salts(load_config("tiny", overrides={"evaluation": {"setup": "domestic", "n_scenes": 2},
                                                          "scenes": {"drop_redraws": 1}}))
