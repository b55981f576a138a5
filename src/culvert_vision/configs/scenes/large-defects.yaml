# Defects larger than one close-up (issue 22): a crack 3 m along the barrel and a wet band over
# 1 m round the wall, on a concrete barrel of the paper's diameter. Neither fits one camera-2
# image (0.69 x 0.57 m at the 0.65 m standoff), so the planner covers each with tiles and the
# condition coding measures the mosaic of the tiles: the crack's length (a single crack of
# known length, `pattern: line`) and the band's area.
name: large-defects
description: a 3 m crack along the barrel and a wet band over 1 m round the wall
culvert:
  length_m: 12.0
  diameter_m: 1.2
robot:
  gimbal_height_above_invert_m: 0.65
  lateral_offset_m: 0.0
sections:
  - x_m: [0.0, 12.0]
    material: concrete
    joint_spacing_m: 2.44
water:
  depth_m: 0.15
site:
  portal_lat_deg: 43.1985
  portal_lon_deg: -78.5770
  azimuth_deg: 0.0
  structure_id: large-defects
  note: made-up site for the test scene
defects:
  - id: C1
    kind: cracking
    pattern: line
    x_m: [1.0, 4.0]
    clock: [2.8, 3.2]
    width_mm: 1.5
    condition_state: 3
    note: one crack 3 m along the barrel at 3 o'clock
  - id: W1
    kind: seepage_wet_staining
    x_m: [6.5, 7.1]
    clock: [1.2, 4.5]
    severity: 4
    condition_state: 2
    note: a wet band 1.04 m round the right wall
