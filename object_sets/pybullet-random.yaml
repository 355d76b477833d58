# The 1000 random objects shipped in pybullet_data (random_urdfs/000..999). Each OBJ is
# already a V-HACD decomposition (one `o` block per convex piece), so no CoACD runs.
name: pybullet-random
description: pybullet_data random_urdfs (1000 objects, ~9-13 cm, already convex pieces)
source:
  kind: pybullet_data
  glob: random_urdfs/*/*.urdf
  name_from: stem
scale: {rule: keep}          # the URDF mesh scale (0.015) is applied first
mass: {rule: range, range_kg: [0.05, 0.3]}
default_category: random_blob
split: {rule: hash}
