"""Numerical tolerances and guards: every small constant of the library, once, with its unit and
why it has its value. (The physical and configurable constants are configuration fields in
``schemas/config``; the thesis' constants are in SPEC.) Changing a value here can change labels:
check the dataset digests.

Naming: ``*_M`` metres, ``*_M2`` square metres, ``*_M3`` cubic metres, ``*_PX`` pixels, ``*_S``
seconds; the rest are dimensionless.
"""

from __future__ import annotations

# ---------------------------------------------------------------- guards against division by zero

# Floor of a vector norm before normalising (dimensionless, or m for positions): far below any
# norm that means something (unit vectors, metres), far above float64's smallest normal.
NORM_FLOOR = 1e-12

# Floor of an elapsed time before dividing by it (s): the first progress tick may come within
# the clock's resolution of the start.
ELAPSED_FLOOR_S = 1e-9

# ---------------------------------------------------------------- rounding slack of float arithmetic

# Slack added before ``floor`` / subtracted before ``ceil`` of a count computed as a float ratio
# (``seconds / time_step``, ``range / bin_width``, expected counts) or compared with an integer
# pixel bound: float64 lands a few ulp off an exact integer (1e-15 relative), never 1e-9.
ROUNDING_SLACK = 1e-9

# A sum of shares that should be 1 (dimensionless): exact in binary for the shares users write.
UNIT_SUM_ATOL = 1e-9

# Numerical rank of a wrench matrix (dimensionless, singular values of unit-scale wrenches).
WRENCH_RANK_TOL = 1e-9

# ---------------------------------------------------------------- geometry

# A point is in front of the camera when its camera-frame depth is above this (m): 1 µm, below
# any near plane, above the noise of a point projected exactly onto the image plane.
IN_FRONT_M = 1e-6

# Two points closer than this coincide (m): a camera origin on its look-to point, a zero-length
# contact-to-contact segment.
COINCIDENT_M = 1e-9

# ``|cross(view, up)|`` below this: the view is vertical and its roll undefined (dimensionless;
# ~0.06°, where the camera's x axis would be dominated by rounding).
PARALLEL_SIN = 1e-3

# ``|x_z|`` above ``1 - UNIT_Z_SLACK``: a unit vector along ±z (dimensionless), where another
# reference axis is taken.
UNIT_Z_SLACK = 1e-9

# Orthonormality of rotation matrices read from float64 records (dimensionless, max |RᵀR - I|
# entry): float64 round trips stay at 1e-15; a sheared or scaled matrix is off by far more.
ROTATION_ATOL = 1e-6

# The same for the poses a proposer plugin returns: they may come from float32 (1e-7 relative,
# accumulated over a few products).
PROPOSED_ROTATION_ATOL = 1e-5

# Unit norm of the quaternions stored as float32 (dimensionless, | |q| - 1 |).
QUATERNION_NORM_ATOL = 1e-3

# Smallest box edge of the prefilter's boxes (m): a flat part of a gripper model still has an
# extent, so that its box test is well defined.
MIN_BOX_EDGE_M = 1e-6

# Snap grid of the workspace and camera-region polygons (m): 1 µm, far below the 1 cm cells,
# merging the rounding slivers of unions.
SNAP_M = 1e-6

# Polygons and faces smaller than this carry no area (m²): slivers of unions and degenerate faces.
SLIVER_AREA_M2 = 1e-10
DEGENERATE_AREA_M2 = 1e-12

# Stored workspace area and look-to volume of an annotation agree with their recomputation
# within this (m², m³): the annotation files round them to 4 decimals.
ANNOTATION_ROUNDING = 1e-4

# ---------------------------------------------------------------- meshes

# A mesh is flat when its smallest extent is below this share of its largest (dimensionless):
# a sheet, not a thin object (1 µm on a 1 m object).
FLAT_EXTENT_RATIO = 1e-6

# Faces lower than this are degenerate (m): zero-area slivers of a triangulation.
DEGENERATE_FACE_HEIGHT_M = 1e-12

# Enclosed volume of a mesh that is zero (m³), and the smallest shell kept when a mesh is split
# at its non-manifold edges (m³; a cube of 10 µm).
ZERO_VOLUME_M3 = 1e-12
MIN_SHELL_VOLUME_M3 = 1e-15

# Narrowest grasp width kept by the antipodal sampler (m): 0.1 mm, two contacts on one face.
MIN_GRASP_WIDTH_M = 1e-4

# The gripper-collision pre-tests' margin (m): a shape and a part whose boxes are this far apart
# along a separating axis, or a box corner this deep inside a convex part, are decided without
# fcl; 0.1 mm is far above fcl's own collision tolerances (~1e-6 m), so fcl would agree.
SEPARATION_SLACK_M = 1e-4

# ---------------------------------------------------------------- images

# Depth-buffer value of the far plane: pybullet writes 1.0 where nothing was drawn; values above
# ``1 - FAR_PLANE_SLACK`` are background (float32 depth buffer, 1e-7 relative).
FAR_PLANE_SLACK = 1e-7

# Bilinear weight of valid pixels above ``1 - FULL_WEIGHT_SLACK``: a shifted pixel whose four
# neighbours are all valid (float32 weights).
FULL_WEIGHT_SLACK = 1e-6

# Barycentric coordinates above ``-BARYCENTRIC_SLACK``: a pixel centre on a triangle edge is
# inside (dimensionless).
BARYCENTRIC_SLACK = 1e-9

# Triangles with a smaller projected (signed) area are degenerate (px²).
DEGENERATE_AREA_PX2 = 1e-12

# The deep check's slack on stored float32 poses (their rounding: ~1e-4 px, ~1e-7 m): a contact
# is on its pixel within 0.5 px + PIXEL_SLACK_PX, and de-projects within the limit + DEPROJECTION_SLACK_M.
PIXEL_SLACK_PX = 1e-3
DEPROJECTION_SLACK_M = 1e-5

# Near plane of the label-consistency rasteriser (m): 1 mm, in front of any camera pose.
RASTER_NEAR_M = 1e-3

# ---------------------------------------------------------------- evaluation

# Weight of eps_FC in the oracle's ranking (dimensionless): eps_FC is below 1, so it only
# breaks ties between grasps with the same run of successful orientations (a share of 12).
ORACLE_TIE_BREAK_WEIGHT = 1e-3

# ---------------------------------------------------------------- gripper descriptions

# A user-given or URDF axis shorter than this is no axis (dimensionless, axes are written as
# unit-scale triples such as "0 0 1").
AXIS_NORM_MIN = 1e-9

# Closing and approach axes count as perpendicular when |cos| of their angle is below this
# (dimensionless): 0.06 mrad, far tighter than any axis a description writes by hand.
PERPENDICULAR_COS = 1e-6

# Step of the central difference of the opening over the driving joint, as a share of the joint's
# range (dimensionless): small against the linkage's curvature, large against float64 rounding.
DIFFERENCE_STEP_SHARE = 1e-6

# Pad vertices this close to the pad's innermost point (along the closing axis) form its contact
# patch (m): 1 mm, the flat of a real pad mesh, far below a finger's thickness.
PAD_SURFACE_TOL_M = 1e-3

# The opening bisection stops this close to the requested opening (m): 1 nm, below any length a
# grasp record stores (float32 metres).
OPENING_TOL_M = 1e-9

# An opening this far outside the hand's limits is taken as the limit (m): 1 µm, the rounding of
# limits written in a description (0.085 on a hand whose joints reach 0.08499999).
LIMIT_SLACK_M = 1e-6

# Jaws that open less than this over their joint range "do not close" (m): 1 mm, below any real
# parallel-jaw stroke.
MIN_OPENING_RANGE_M = 1e-3

# The opening rate (m of opening per rad or m of the driving joint) below which a simulated hand's
# closing speed is not converted through it (m/rad): 1 µm per rad, far below any hand's rate
# (the Robotiq 2F-85 ~0.1 m/rad), it only keeps a joint at its limit from dividing by zero.
MIN_OPENING_RATE = 1e-6

# Two faces of a convex piece meeting at less than this angle (rad) are one facet in a drawing
# (``objects preview`` draws its outline, not the triangulation's diagonals): 1 mrad.
FACET_EDGE_ANGLE_RAD = 1e-3

# A thickness probe starts this far inside its face and ignores hits closer than this (m): 1 µm,
# clear of the face's own triangle in float64, far below any wall a scanned mesh has.
RAY_START_INSET_M = 1e-6

# ---------------------------------------------------------------- hull deviation

# A surface point this far inside another hull's planes counts as inside that hull (m): 1 µm,
# above the rounding of CoACD's float32 vertices, far below the 2 mm bound the measure checks.
HULL_INSIDE_TOL_M = 1e-6

# Probe distance along a hull face's outward normal (m): 10 µm; a face between two hulls (a cut)
# has its probe inside the neighbour, a face of the union's outside does not.
HULL_PROBE_OFFSET_M = 1e-5
