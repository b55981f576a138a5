# Viewpoint planner (paper III-C): weights of the dimensionless cost terms, the standoff, the
# stage-1 grid, the travel window and the quality bounds. Metres and degrees.
#
# Chosen for the paper's culvert (1.2 m diameter, gimbal ~0.1 m above the axis) and the
# default rig (camera-2: 2448 x 2048 px, f = 2320 px, a 56 x 48 deg field of view; pan
# +-60 deg, tilt +-22.5 deg).

# Standoff d*, camera centre to ROI centre. In a 1.2 m pipe the side walls are ~0.6 m from the
# gimbal and, at the 60 deg pan limit, the nearest view of a side wall is from ~0.64 m: a larger
# d* (0.7-0.8 m) could only be had by looking more obliquely, which the obliquity term fights.
# With 0.65 m (gimbal 0.1 m above the axis) the planner reaches d* within 10 % for the walls
# from 2 to 4 and 8 to 10 o'clock (ranges 0.63-0.72 m, 31-35 deg off the normal); the crown,
# the invert and their shoulders need the +-22.5 deg tilt limit and end up off-centre at
# 0.73-1.06 m, 56-68 deg off the normal. At 0.65 m a pixel is 0.28 mm on the wall and the
# image spans 0.69 x 0.57 m.
standoff_m: 0.65

# Target share of the image (W x H) the ROI's projected bounding box should fill. A typical
# proposal (0.15-0.3 m across) at 0.65 m fills 6-25 %; 15 % keeps the size term from pulling
# the range away from d* (range is what keeps camera-2 in focus) while still favouring a
# close view of a small ROI.
target_area_fraction: 0.15

# Margin alpha: every ROI point should stay alpha * min(W, H) (here 102 px) inside the image.
margin_fraction: 0.05

# Softplus sharpness beta of the coverage term, per image fraction: the penalty rises over
# ~1/beta of the image (20 px) around the margin line.
softplus_sharpness: 100.0

# Points more than this far off the optical axis (or behind the camera) cost as if far
# outside the image.
lens_cone_deg: 70.0

# ROIs with more points are subsampled (extremes first) for the optimisation; the quality
# checks and the reported figures use every point.
max_points: 24

# Merge ROIs that one pose images within the merge bounds into one stop of the schedule.
merge: true

weights:
  coverage: 100.0     # effectively hard: a point 1 % of the image past the margin costs ~1
  centering: 4.0      # squared offset of the ROI centroid from the principal point, image fractions
  size: 1.0           # squared error of the area fraction
  obliquity: 1.0      # (1 - cos(view angle))^2: 0.02 at 30 deg (the side walls), 0.38 at 67.5 deg
  range: 4.0          # ((range - d*) / d*)^2: 10 % off d* costs 0.04
  move: 0.002         # stage 2: pan / tilt away from the grid seed, per tolerance squared
  translation: 0.002  # stage 2: x away from the grid seed, per tolerance squared

# Stage-2 tolerances Delta of the move and translation terms (and the variable scaling).
tolerances:
  pan_deg: 5.0
  tilt_deg: 5.0
  x_m: 0.1

# Stage-1 grid: pan and tilt over the gimbal limits, x relative to each ROI's centre from
# -quality.max_range_m to +x_ahead_m (camera-2 cannot look back past ~88 deg, so poses far
# past the ROI never see it).
grid:
  pan_step_deg: 2.5
  tilt_step_deg: 2.5
  x_step_m: 0.05
  x_ahead_m: 0.15

# The axial window the planner may choose from: the paper minimises reverse motion.
travel:
  reverse_tolerance_m: 0.2
  max_advance_m: 10.0

# Bounds a pose must meet to image an ROI. The crown and the invert can only be seen 67.5 deg
# off their normal with a +-22.5 deg tilt, hence 75 deg.
quality:
  min_range_m: 0.25              # closer than this camera-2's 8 mm lens does not focus
  max_range_m: 1.6               # farther, a pixel is over 0.7 mm on the wall
  max_obliquity_deg: 75.0
  merge_range_tolerance: 0.35      # a merged stop keeps every ROI's range within 35 % of d*
  merge_obliquity_slack_deg: 10.0  # ... and its view at most 10 deg more oblique than its own

stage2:
  max_iter: 50
  fd_step_rad: 1.0e-4
  fd_step_m: 1.0e-4

# Tiled close-ups: an ROI no single pose frames with the margin ("too large") is covered by a
# set of close-ups (a greedy set cover over its unrolled patch, planned in one batch), each
# tile a square of the footprint camera-2 frames at the standoff, shrunk by the overlap.
# Also tiled: an ROI larger than a tile whose single (feasible) view sees less than
# min_fine_share of its unrolled patch at fine_mm_per_px or finer (inside the image with the
# margin, within the range bounds; resolution as in coverage.json). 1.5 mm/px is the cell the
# condition coding measures regions on (condition/run.py); a long ROI framed from afar (its
# far end at grazing range, past max_range_m) falls under half and is tiled, a compact one
# framed from 1-1.4 m is not. Measured: large-defects' 3 m crack and 1.15 m band see 44 % of
# their patch from their single views (tiled: crack 3.03 m of 3.01, band 0.58 m2 of 0.49);
# make demo's single views of ROIs larger than a tile 57-99 % (kept: its findings and 34
# close-ups identical with and without the rule). The margin is thin (0.44 against 0.57).
# fine_mm_per_px: null: rule off.
# With tile_far_single_views, every ROI larger than a tile whose single view is farther than
# the standoff's merge tolerance is tiled (85 close-ups instead of 19 on make demo), unless
# the tiles cover less than min_share_over_single of it. Not tiled: ROIs whose near end is
# over max_distance_m ahead (a nearer waypoint sees them, and their extent along the barrel
# is poorly known from afar).
tiling:
  enabled: true
  max_tiles: 12
  overlap_fraction: 0.2
  cell_m: 0.02
  target_share: 0.98
  max_distance_m: 4.0
  min_share_over_single: 0.9
  fine_mm_per_px: 1.5
  min_fine_share: 0.5
  # true: tile every ROI one far view frames whole (finer, but ~2x the close-ups and field time)
  tile_far_single_views: false
