# The thesis configuration (SPEC defaults): 50 tables + 50 shelves, ~1000 scenes
# over the three splits, CoACD fast profile. For real runs on a cluster.
objects:
  sets: [procedural-household, blocks, pybullet-household, pybullet-random]
