# The thesis configuration (SPEC defaults): 50 tables + 50 shelves, ~1000 scenes over the
# three splits, CoACD fast profile. For real runs on a cluster.
#
# Objects (thesis §5.2.1): 20 objects per EGAD shape-complexity value 0..7, drawn (seeded,
# stage objects.select, recorded in its selection.json) from the built-in household-like
# sets first and topped up from pybullet's random blobs where a value has too few -- as the
# thesis topped up YCB/BigBIRD/ShapeNet with the EGAD training set. What it cannot match
# offline: the thesis's 137 meshes came from YCB, BigBIRD, ShapeNet and EGAD, none of which
# is bundled; the built-in household sets are procedural shapes and pybullet_data meshes,
# so the complexity values they cover (and the categories) differ, and the blobs stand in
# for EGAD's evolved shapes. Add your own manifests to objects.sets and to the first tier
# of objects.select.fill_from to get closer.
#
# Masses and friction (the thesis's physical parameters, as far as built-in sets allow):
# masses by each set's rule -- procedural-household 500 kg/m^3, blocks 600 kg/m^3,
# pybullet-household 400 kg/m^3 (volume x density), pybullet-random U(0.05, 0.3) kg; the
# thesis used YCB's mass table, ShapeNet table masses x U(a, b) and EGAD U(0.4, 0.6) kg
# (object_sets/README.md "Masses" has the manifests). Friction: objects lateral 1.0,
# rolling and spinning 0.001 (objects.*_friction); finger pads and palm 1.0
# (scenes.grasp_test.gripper_friction); force closure mu ~ N(0.4, 0.1^2) (grasps.robustness).
objects:
  sets: [procedural-household, blocks, pybullet-household, pybullet-random]
  select:
    per_complexity: 20
    levels: [0, 7]
    fill_from:
      - [procedural-household, blocks, pybullet-household]
      - pybullet-random
