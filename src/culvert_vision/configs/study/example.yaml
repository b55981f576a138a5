# Example rig study (issue 22): 72 designs (36 geometries x settle x speed) x 3 diameters.
# `culvert-vision rig study configs/study/example.yaml --out study` (about 10 min on 2 cores).
name: example
diameters_m: [0.9, 1.2, 1.8]
scenes_per_diameter: 1
scene_length_m: 15.0
defects_per_scene: 6
waypoint_spacing_m: 5.0
water_depth_m: 0.15
seed: 0
target:
  mm_per_px: 0.35          # a close-up that resolves a 0.7 mm crack over 2 px
  min_reachable_share: 0.7
include_paper_rig: true    # the paper's rig: 0.65 m mount, +-60 / +-22.5 deg, 8 mm lens
sweep:
  mount_height_m: [0.45, 0.65]
  mount_lateral_m: [0.0]
  pan_limit_deg: [60, 120, 180]
  tilt_limit_deg: [22.5, 45, 90]
  lens:
    - {name: "8 mm / BFS 5 MP", focal_mm: 8, pixel_um: 3.45, width_px: 2448, height_px: 2048}
    - {name: "12 mm / BFS 5 MP", focal_mm: 12, pixel_um: 3.45, width_px: 2448, height_px: 2048}
  camera1_hfov_deg: [101.0]
  settle_s: [2.0, 5.0]
  speed_m_s: [0.3]
