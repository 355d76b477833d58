"""Shared simulation code of the objects, furniture and scenes families (no stage).

The only code that talks to pybullet; nothing outside this package indexes a pybullet tuple.

- ``physics`` — the pybullet world wrapper: its own client, the engine parameters, the
  per-step calls bound once to the client (``BoundCalls``), the camera call, the contact
  rows decoded (``Contacts``), poses in the link frame;
- ``gripper_model`` — one geometric model of a parallel-jaw hand (a box preset or a robot
  description): convex pieces in the TCP frame at any opening, joints, mimic, moving TCP;
- ``gripper_sim`` — the hand as a pybullet body (the box gripper or a description's hand;
  pads, pad travel, mimic joints enforced);
- ``gripper_collision`` — the hand's fcl shapes (``BoxGripper``, ``ConvexGripper``) against
  obstacles (python-fcl);
- ``scene_model`` — in-memory description of a furniture unit and a settled scene.
"""
