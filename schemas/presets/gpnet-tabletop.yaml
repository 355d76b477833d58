# GP-net tabletop dataset (thesis §4.3, SPEC §9): one object per scene in each stable pose
# (p >= 0.01, <= 25) on a plane, 20 images per pose from a camera sphere (d 0.4-1.1 m,
# phi 0-70 deg), objects scaled to a random width in [0.06, 0.10] m, up to 100 grasps per
# object, static label eps_FC >= 0.5 and collision-free open gripper (eq. 4.2).
# Default size: 4 objects of the train split, at most 5 stable poses each (<= 400 images),
# minutes on 2 cores. Units: 5 stable poses of one object each (tabletop.images_per_unit: 100
# images), so a unit stays the same size at any scale.
# Thesis scale per object (25 stable poses x 20 images): --set tabletop.max_stable_poses=25,
# 5 units per object of ~10 MB on disk each (measured at 640x480: 5 poses x 20 images of the
# built-in box, 10.4 MB). The thesis's 1492 KIT/3DNet meshes are not bundled: add
# --set 'objects.sets=[<your manifests>]' --set objects.max_per_set=null --split all (the
# manifests' scale rule random_width).
objects:
  sets: [tabletop-procedural, tabletop-household]
  max_per_set: 2
grasps:
  target_count: 100
furniture:
  n_tables: 0
  n_shelves: 0
tabletop:
  label: gpnet
  images_per_pose: 20
  max_stable_poses: 5
  max_grasps_per_object: 100
