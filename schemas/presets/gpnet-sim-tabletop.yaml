# GP-net tabletop labels (thesis §4.3, eq. 4.2; as gpnet-tabletop) for the sim-tabletop evaluation
# (thesis §5.4.1): the objects of sim-tabletop's sets (procedural-household, blocks,
# pybullet-household, 12 each, kept at their own size; the train and val splits are the training
# data, the test split is what sim-tabletop evaluates on) and the camera in a band about
# sim-tabletop's (d = 0.6 m, phi = 60 deg): d 0.5-0.7 m, phi 45-70 deg. One object per scene in at
# most 5 stable poses, 10 images per pose: 26 train objects (<= 1300 images), 4 val objects.
# The training data of the tabletop learning curve (bench/learnability.py --preset gpnet-sim-tabletop).
objects:
  sets: [procedural-household, blocks, pybullet-household]
  max_per_set: 12
grasps:
  target_count: 100
furniture:
  n_tables: 0
  n_shelves: 0
tabletop:
  label: gpnet
  images_per_pose: 10
  max_stable_poses: 5
  max_grasps_per_object: 100
  camera:
    distance_m: [0.5, 0.7]
    inclination_deg: [45.0, 70.0]
