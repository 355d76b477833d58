"""Shared simulation code of the objects, furniture and scenes families (no stage).

- ``physics`` — the pybullet world wrapper, the only place that talks to pybullet's tuples;
- ``gripper_sim`` — the parallel-jaw gripper as a pybullet body;
- ``gripper_collision`` — gripper model collision checks (python-fcl);
- ``scene_model`` — in-memory description of a furniture unit and a settled scene.
"""
