"""Shared simulation code of the objects, furniture and scenes families (no stage).

The only code that talks to pybullet; nothing outside this package indexes a pybullet tuple.

- ``physics`` — the pybullet world wrapper: its own client, the engine parameters, the
  per-step calls bound once to the client (``BoundCalls``), the camera call, the contact
  rows decoded (``Contacts``), poses in the link frame;
- ``gripper_sim`` — the parallel-jaw gripper as a pybullet body (pads, pad travel);
- ``gripper_collision`` — gripper model collision checks (python-fcl);
- ``scene_model`` — in-memory description of a furniture unit and a settled scene.
"""
