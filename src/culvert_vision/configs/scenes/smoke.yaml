# A short, fast scene for tests and quick demos: 10 m, a metal extension and a concrete barrel,
# four defects (one at the junction, one on the invert, one wrapping past the crown).
name: smoke
description: short test culvert, four defects
culvert:
  length_m: 10.0
  diameter_m: 1.2
robot:
  gimbal_height_above_invert_m: 0.65
  lateral_offset_m: 0.0
sections:
  - x_m: [0.0, 6.0]
    material: corrugated_metal
    joint_spacing_m: 6.1
  - x_m: [6.0, 10.0]
    material: concrete
    joint_spacing_m: 2.44
water:
  depth_m: 0.203
defects:
  - id: D01
    kind: rust_staining
    x_m: [2.5, 3.2]
    clock: [1.5, 3.0]
    severity: 3
  - id: D02
    kind: debris_invert
    x_m: [4.0, 4.8]
    clock: [5.2, 6.8]
    severity: 2
  - id: D03
    kind: joint_offset
    x_m: [5.90, 6.14]
    clock: [8.0, 4.0]
    severity: 5
    note: junction of the extension and the older section
  - id: D04
    kind: efflorescence
    x_m: [7.5, 8.2]
    clock: [10.5, 0.5]
    severity: 2
