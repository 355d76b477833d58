# The embedded default: finishes on a 2-core laptop in ~15 minutes and gives a
# few hundred labelled images. Same algorithms and constants as `domestic`,
# fewer units.
objects:
  sets: [procedural-household, blocks, pybullet-household]
  max_per_set: 12
grasps:
  target_count: 120
furniture:
  n_tables: 6
  n_shelves: 6
scenes:
  scenes_per_split: {train: 8, val: 2, test: 2}
  scenes_per_shard: 1
  grasp_test:
    max_grasps_per_object: 40
