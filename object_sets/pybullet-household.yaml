# The real object meshes that ship with pybullet_data. URDF sources bring their own mesh
# scale (and, for duck/teddy/mug, a V-HACD collision mesh made of convex pieces); the bare
# meshes get a per-object factor to a household size.
name: pybullet-household
description: duck, teddy, mug, bunny, soccer ball, torus, jenga, domino, toys
source:
  kind: pybullet_data
  files:
    duck: duck_vhacd.urdf
    teddy: teddy_vhacd.urdf
    jenga: jenga/jenga.urdf
    domino: domino/domino.urdf
    soccerball: soccerball.obj
    toy_cube: toys/cube.obj
    toy_cylinder: toys/cylinder.obj
    toy_prism: toys/prism.obj
    sphere: sphere_smooth.obj
    torus: torus/torus_textured.obj
    bunny: bunny.obj
    mug: objects/mug.urdf
scale:
  rule: factor
  factor: 1.0
  factors: {bunny: 0.06, soccerball: 0.1, torus: 0.06, sphere: 0.035}
mass: {rule: density, density: 400.0}
categories:
  duck: toy
  teddy: toy
  "toy_*": toy
  mug: mug
  jenga: block
  domino: block
  bunny: figurine
  soccerball: ball
  sphere: ball
  torus: ring
split: {rule: hash}
