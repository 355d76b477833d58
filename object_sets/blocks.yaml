# Cuboids and cylinders: the "simple" evaluation objects (thesis §5.4).
name: blocks
description: cuboids and cylinders of graspable sizes (convex, exact single hulls)
source: {kind: builtin, generator: blocks, count: 12}
scale: {rule: keep}
mass: {rule: density, density: 600.0}
categories:
  "cube*": block
  "cuboid*": block
  "cylinder*": cylinder
split: {rule: hash}
