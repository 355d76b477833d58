"""Scenes family: stage ``scenes.simulate`` (SPEC §4-§6, thesis Alg. 5.1-5.3).

Stage:
- ``scenes.simulate`` — ``simulate_stage``: one shard per unit, dispatched on ``config.tabletop``
  to ``scene_simulation`` (domestic: a batch of scenes per unit) or ``stages.tabletop``.

Algorithms (one module each):
- ``scene_drop`` — Algorithm 5.1: drop objects one at a time onto a furniture unit;
- ``rendering`` — robot-head camera poses, pinhole projection, rendered images;
- ``sensor_noise`` — structured-light (Kinect-style) depth noise;
- ``grasp_prefilter`` — geometric prefilter of the grasp test (python-fcl);
- ``grasp_testing`` — Algorithm 5.2: grasp test, 12 orientations, outcome causes;
- ``grasp_trial`` — one physics trial of the grasp test in phases (approach, close, lift, hold, judge);
- ``contact_projection`` — Algorithm 5.3: project tested grasps, keep the visible ones;
- ``label_consistency`` — image-label consistency geometry of ``homegrasp check --deep``.
"""
