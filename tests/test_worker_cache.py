"""Heavy set-up once per worker: the per-process input cache of ``scenes.simulate``.

- A committed unit is read once per process; a unit directory replaced by a new commit
  (renamed into place, as ``Store.commit`` does) is read again; cached arrays are read-only.
- Results do not depend on which worker ran which unit: the same scenes run in one process
  (the cache warm from the earlier units) and on 2 pool workers (another assignment, each
  process with its own cache) give the same digest.
- The worker's memory counters (``worker.rss_mb``, ``worker.peak_rss_mb`` of every done
  record) follow the process: they rise with a 64 MB block and the current one falls again.
"""

from __future__ import annotations

import os
import shutil

import numpy as np
import pytest
from test_scenes_stage import cube_grasps

from homegrasp.pipeline.io.objects import write_grasps
from homegrasp.pipeline.store import open_store
from homegrasp.pipeline.worker import memory_mb
from homegrasp.schemas.config import load_config
from homegrasp.stages.scenes.scene_simulation import (
    NAME,
    cached_grasps,
    clear_input_cache,
    input_cache_info,
)

from conftest import copy_root
from stage_runs import run_stages_for_test


def test_memory_counters_follow_the_process():
    rss0, _ = memory_mb()
    block = np.full(64 * 2**20 // 8, 1.0)  # 64 MiB, every page written
    rss1, peak1 = memory_mb()
    del block
    rss2, peak2 = memory_mb()
    assert rss1 - rss0 > 48 and peak1 >= rss1 - 1
    assert rss1 - rss2 > 48 and peak2 >= peak1


def test_a_unit_is_read_once_and_again_after_a_new_commit(tmp_path):
    unit = tmp_path / "objects.grasps" / "cube"
    write_grasps(unit, cube_grasps("cube", 0.05, 3))
    clear_input_cache()
    first = cached_grasps(unit)
    info = input_cache_info()
    again = cached_grasps(unit)
    assert again is first and input_cache_info()["hits"] == info["hits"] + 1
    assert len(first.width) == 6 and not first.T_obj_tcp.flags.writeable
    with pytest.raises(ValueError):
        first.width[0] = 1.0  # shared between units: never mutated
    # A new commit of the unit: written aside, the old directory moved away, the new one renamed in.
    new = tmp_path / "objects.grasps" / ".tmp-cube"
    write_grasps(new, cube_grasps("cube", 0.06, 5))
    os.rename(unit, tmp_path / "stale")
    os.rename(new, unit)
    shutil.rmtree(tmp_path / "stale")
    fresh = cached_grasps(unit)
    assert fresh is not first and len(fresh.width) == 10 and np.allclose(fresh.width, 0.06)


@pytest.mark.slow
def test_digest_does_not_depend_on_which_worker_ran_which_unit(tmp_path, tiny_upstream, tiny_dataset):
    """b is ``tiny_dataset``: its scene units ran through the CLI on 2 pool workers (each process
    with its own cold cache); a runs the same units here, one after the other in this process."""
    config = load_config("tiny")
    a = copy_root(tiny_upstream, tmp_path / "a")
    # a: every scene unit in this one process, one after the other (the cache is warm after the first).
    clear_input_cache()
    report = run_stages_for_test(a, config, stages=[NAME], workers=1)
    assert report.failed == 0 and report.ran == 2
    assert input_cache_info()["hits"] > 0
    recs_a, recs_b = open_store(a).done_records(NAME), open_store(tiny_dataset).done_records(NAME)
    assert len({r.pid for r in recs_b.values()}) == 2, "both pool workers ran units"
    assert open_store(a).dataset_digest([NAME]) == open_store(tiny_dataset).dataset_digest([NAME])
    assert {k: r.digest for k, r in recs_a.items()} == {k: r.digest for k, r in recs_b.items()}
