# Culvert 110, Gasport NY (the paper's site): 66 m long, 1.2 m in diameter, under the Erie Canal.
# A corrugated metal extension at the entrance joined to the older concrete barrel (the junction
# is the defect inspectors report most: the paper's ROI 1), and original stone masonry at the far
# end. 8 in (0.203 m) of standing water on the invert; no light but the robot's away from the portals.
# Lengths in metres; clock positions in hours looking along +x (12 crown, 3 right wall, 6 invert),
# read clockwise from clock[0] to clock[1]. Severity: 1 (minor) to 5 (severe).
name: culvert-110
description: Erie Canal Culvert 110 (Gasport, NY), as in the paper
culvert:
  length_m: 66.0
  diameter_m: 1.2
robot:
  gimbal_height_above_invert_m: 0.65
  lateral_offset_m: 0.03
sections:
  - x_m: [0.0, 14.0]
    material: corrugated_metal
    corrugation: {pitch_m: 0.068, depth_m: 0.013, form: annular}
    joint_spacing_m: 6.1
    note: later extension, 68 x 13 mm annular corrugated steel
  - x_m: [14.0, 52.0]
    material: concrete
    joint_spacing_m: 2.44
    note: older cast concrete barrel
  - x_m: [52.0, 66.0]
    material: stone_masonry
    block_m: [0.45, 0.30]
    note: original stone masonry
junction_gap_m: 0.03
water:
  depth_m: 0.203
  ripple: 0.03
# Approximate: Gasport, NY, where the canal crosses; the barrel runs about south to north.
site:
  portal_lat_deg: 43.1958
  portal_lon_deg: -78.5768
  azimuth_deg: 0.0
  structure_id: culvert-110
  note: approximate location for the demo's GeoJSON, not surveyed
lighting:
  portal_ambient: 0.6
  ambient_decay_m: 2.5
  ambient_floor: 0.0005
  flood_w: 50.0
  inspection_w: 20.0
defects:
  - id: D01
    kind: joint_offset
    x_m: [13.90, 14.14]
    clock: [7.5, 4.5]
    severity: 5
    depth_profile: {shape: step, depth_m: 0.035}
    note: junction of the extension and the older section (paper ROI 1), offset and open
  - id: D02
    kind: deformation
    x_m: [1.6, 2.6]
    clock: [10.0, 12.0]
    severity: 2
    note: shallow inward dent of the crown plates
  - id: D03
    kind: rust_staining
    x_m: [3.2, 4.0]
    clock: [1.5, 3.0]
    severity: 2
    note: rust staining at the corrugations
  - id: D04
    kind: ice_invert
    x_m: [5.4, 6.6]
    clock: [5.0, 7.0]
    severity: 2
    note: ice sheet on the standing water
  - id: D05
    kind: rust_staining
    x_m: [7.5, 8.6]
    clock: [8.5, 10.5]
    severity: 3
  - id: D06
    kind: corrosion_section_loss
    x_m: [10.3, 10.9]
    clock: [3.4, 4.3]
    severity: 4
    observations: [section_loss, perforation]
    note: perforation at the water line
  - id: D07
    kind: efflorescence
    x_m: [14.3, 15.1]
    clock: [11.0, 1.0]
    severity: 2
    note: mineral scaling near the crown
  - id: D08
    kind: cracking
    x_m: [16.5, 17.6]
    clock: [1.0, 2.5]
    severity: 3
    note: concentrated cracking
  - id: D09
    kind: debris_invert
    x_m: [18.0, 19.2]
    clock: [5.2, 6.9]
    severity: 2
  - id: D10
    kind: spalling
    x_m: [24.0, 24.5]
    clock: [9.0, 10.0]
    severity: 3
  - id: D11
    kind: seepage_wet_staining
    x_m: [28.6, 29.6]
    clock: [2.0, 4.0]
    severity: 3
    note: dark wet staining below a joint
  - id: D12
    kind: joint_separation
    x_m: [38.32, 38.48]
    clock: [8.0, 4.0]
    severity: 3
  - id: D13
    kind: efflorescence
    x_m: [55.0, 56.0]
    clock: [8.5, 10.0]
    severity: 2
    note: white deposits on the masonry joints
# How the culvert changes with time (culvert-vision sim age culvert-110 --months 12): the
# cracking widens by 0.05 mm and lengthens by 2 cm a month, the wet stain grows by 4.5 % of its
# area a month, the spall is repaired and two new defects appear; the rest is stable.
progression:
  rates:
    D08: {width_mm_per_month: 0.05, length_m_per_month: 0.02}
    D11: {area_per_month: 0.045}
  repaired: [D10]
  new: 2
