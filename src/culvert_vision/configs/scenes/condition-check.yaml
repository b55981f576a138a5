# Defects of known size for measuring from close-ups (issue 14): cracks of three widths on the
# concrete barrel (one below camera-2's resolution at 0.65 m, about 0.28 mm/px), spalls and
# stains of known extents, rust on the metal extension. Each defect fits one close-up
# (< 0.45 m across). `condition_state` is the state an inspector gives each (AASHTO MBEI:
# RC cracks < 0.3 mm CS1, 0.3-1.3 mm CS2, wider CS3; spalls <= 25 mm deep and <= 150 mm across
# CS2, beyond either CS3).
name: condition-check
description: defects of known widths and sizes for measurement and condition states
culvert:
  length_m: 16.0
  diameter_m: 1.2
robot:
  gimbal_height_above_invert_m: 0.65
  lateral_offset_m: 0.0
sections:
  - x_m: [0.0, 4.0]
    material: corrugated_metal
    joint_spacing_m: 6.1
  - x_m: [4.0, 16.0]
    material: concrete
    joint_spacing_m: 2.44
water:
  depth_m: 0.15
site:
  portal_lat_deg: 43.1985
  portal_lon_deg: -78.5770
  azimuth_deg: 0.0
  structure_id: condition-check
  note: made-up site for the test scene
defects:
  - id: R1
    kind: rust_staining
    x_m: [2.0, 2.3]
    clock: [2.2, 3.2]
    severity: 2
    condition_state: 2
  - id: C1
    kind: cracking
    x_m: [5.0, 5.35]
    clock: [2.0, 3.0]
    width_mm: 0.2
    condition_state: 1
    note: hairline, below camera-2's resolution from the planned standoff
  - id: C2
    kind: cracking
    x_m: [6.5, 6.85]
    clock: [9.0, 10.0]
    width_mm: 0.8
    condition_state: 2
  - id: C3
    kind: cracking
    x_m: [8.0, 8.35]
    clock: [2.0, 3.0]
    width_mm: 2.0
    condition_state: 3
  - id: S1
    kind: spalling
    x_m: [9.5, 9.62]
    clock: [9.3, 9.7]
    depth_mm: 15
    condition_state: 2
    note: small and shallow (CS2 by 1080)
  - id: S2
    kind: spalling
    x_m: [11.0, 11.3]
    clock: [2.0, 3.0]
    depth_mm: 40
    condition_state: 3
    note: deep and wide (CS3 by 1080)
  - id: E1
    kind: efflorescence
    x_m: [12.5, 12.85]
    clock: [9.0, 10.0]
    condition_state: 2
  - id: W1
    kind: seepage_wet_staining
    x_m: [14.0, 14.35]
    clock: [2.0, 3.0]
    condition_state: 2
