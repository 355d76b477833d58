"""homegrasp stages: one sub-package per stage family, one module per thesis algorithm.

- ``objects``   — ``objects.prepare``, ``objects.grasps`` (SPEC §2);
- ``furniture`` — ``furniture.annotate`` (SPEC §3);
- ``scenes``    — ``scenes.simulate`` (SPEC §4-§6, Alg. 5.1-5.3);
- ``dataset``   — ``dataset.balance`` (SPEC §7);
- ``sim``       — the pybullet world wrapper and gripper models the families share.
- ``sampling``  — area-weighted sampling on triangles (grasp contacts, workspace positions).

Stage modules depend on ``homegrasp.pipeline``'s stage contract and on
``homegrasp.schemas``; the registry of all stages is ``homegrasp.registry``.
"""
