"""Tabletop family (SPEC §9; thesis §3.3 VG-dset, §4.3 GP-net): with ``config.tabletop`` set,
the ``scenes.simulate`` stage (``stages.scenes.simulate_stage``) builds single-object tabletop
scenes here.

Modules:
- ``tabletop_scenes`` — stable poses on a plane, cameras on a sphere, static labels (eq. 4.2,
  Alg. 3.1 with the flip rule), one shard per object: the tabletop units of ``scenes.simulate``.
"""
