"""Objects family: stages ``objects.prepare`` and ``objects.grasps`` (SPEC §2).

Stages:
- ``objects.prepare`` — ``object_preparation``: load, clean, repair, scale, CoACD, mass,
  inertia, stable poses, shape complexity; one unit per object.
- ``objects.grasps`` — ``grasp_sampling``: antipodal sampling, robust force closure
  eps_FC and the 12-orientation collision mask; one unit per object.

Algorithms (one module each):
- ``mesh_cleaning`` — load, clean, repair and validate meshes (step 1);
- ``convex_decomposition`` — CoACD with a content-hash cache (step 3);
- ``object_metrics`` — stable poses, EGAD shape complexity, grasp difficulty (steps 5-6);
- ``procedural_objects`` — the built-in generators (``blocks``, ``procedural-household``);
- ``force_closure`` — robust force closure eps_FC, vectorised.
"""
