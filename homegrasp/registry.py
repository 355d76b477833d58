"""The stage registry: every stage of homegrasp, one declaration each, in pipeline order.

This is the one place that names the stage modules. The ``homegrasp`` CLI
(``homegrasp.cli``, its only importer in the library; the tests bind it in
``tests/stage_runs.py``) hands ``REGISTRY`` to the engine and the checker; the engine
puts this module's import path into every unit payload, so a pool process or a Ray
worker loads the same registry. A new stage is one ``STAGE = Stage(...)`` in
its family's module (with its layout and checks) plus one line here.
"""

from __future__ import annotations

from homegrasp.pipeline.stage import StageRegistry
from homegrasp.stages.dataset import balancing
from homegrasp.stages.evaluation import eval_scenes, trials
from homegrasp.stages.evaluation.report import EVALUATION
from homegrasp.stages.furniture import furniture_annotation
from homegrasp.stages.objects import grasp_sampling, object_preparation, object_selection
from homegrasp.stages.scenes import simulate_stage

REGISTRY = StageRegistry((
    object_preparation.STAGE,     # objects.prepare    SPEC §2: load, clean, CoACD, mass, stable poses
    grasp_sampling.STAGE,         # objects.grasps     SPEC §2: antipodal sampling + eps_FC
    furniture_annotation.STAGE,   # furniture.annotate SPEC §3: workspaces, camera regions
    object_selection.STAGE,       # objects.select     SPEC §2 step 6: complexity-balanced objects (§5.2.1)
    simulate_stage.STAGE,         # scenes.simulate    SPEC §4-§6: Alg. 5.1, 5.2, 5.3 (domestic);
                                  #                    with config.tabletop SPEC §9 (GP-net / VG-dset)
    balancing.STAGE,              # dataset.balance    SPEC §7
    # Evaluation (SPEC §10): no units unless evaluation.setup is tabletop or domestic.
    eval_scenes.STAGE,            # evaluation.scenes  sim-tabletop / sim-domestic scenes
    trials.STAGE,                 # evaluation.trials  trial loop of one proposer per scene
), module=__name__)

# The report and proposer tools the ``evaluate`` commands use.
__all__ = ["REGISTRY", "EVALUATION"]
