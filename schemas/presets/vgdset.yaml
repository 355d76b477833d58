# VG-dset (thesis §3.3, SPEC §9): one object per scene in each stable pose on a plane, 100
# images per pose from a camera sphere (d 0.4-1.1 m, phi 0-70 deg), a random omega per grasp
# and camera pose, grasps approaching from below (beta > 90 deg) flipped by a further 180 deg,
# static label: robust Ferrari-Canny eps_Q >= 0.002 and a collision-free linear approach;
# the (Psi, beta, phi) sub-sampling of §3.3.2 is the balancing stage (view "vgdset").
# Default size: 2 built-in objects (a box and the duck) of the train split, at most 2 stable
# poses each (<= 400 images), minutes on 2 cores. Units: one stable pose of one object each
# (tabletop.images_per_unit: 100 images), so a unit stays the same size at any scale.
# Thesis scale per object (25 stable poses x 100 images): --set tabletop.max_stable_poses=25,
# 25 units per object of 10-11 MB on disk each (measured at 640x480: box 10.2 MB, duck 10.9 MB,
# worker peak RSS ~380 MB). The thesis's 1492 meshes with Dex-Net's grasps are not bundled:
# add --set 'objects.sets=[<your manifests>]' --set objects.max_per_set=null --split all.
objects:
  sets: [procedural-household, pybullet-household]
  max_per_set: 1
grasps:
  target_count: 100
furniture:
  n_tables: 0
  n_shelves: 0
tabletop:
  label: vgdset
  images_per_pose: 100
  max_stable_poses: 2
  max_grasps_per_object: 100
balance:
  name: vgdset
