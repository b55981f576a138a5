# Default rig of DESIGN.md: Boston Dynamics Spot, ZED 2i (camera-1, proposals + depth),
# FLIR Blackfly S 5 MP with an 8 mm lens (camera-2, close-ups) on a pan-tilt gimbal.
# Positions in metres, relative to the gimbal rotation centre, body-aligned axes
# (+x forward, +y left, +z up). Angles in degrees.
name: spot-zed2i-blackfly
camera1:
  model: ZED 2i HD720 (left, rectified)
  width: 1280
  height: 720
  fx: 528.0
  fy: 528.0
  cx: 640.0
  cy: 360.0
  position_m: [0.10, 0.0, -0.08]
  pitch_deg: 0.0          # positive looks down
  depth_min_m: 0.3
  depth_max_m: 20.0
  # With the flood light on, exposure is short enough to take the frame while walking at
  # 0.3 m/s (under 1 px of motion blur at the image corner, the robot moves 5.5 mm while the
  # rolling shutter reads out a 60 Hz frame); a rig with a longer exposure stops for its frames.
  # Measure both on the rig you fly: `culvert-vision rig show` prints the motion check.
  exposure_ms: 1.5
  readout_ms: 16.7
camera2:
  model: Blackfly S BFS-U3-51S5C, 8 mm lens, 3.45 um pixels
  width: 2448
  height: 2048
  fx: 2320.0
  fy: 2320.0
  cx: 1224.0
  cy: 1024.0
  position_m: [0.06, 0.0, 0.0]   # optical centre on the gimbal head at pan = tilt = 0
gimbal:
  pan_limits_deg: [-60.0, 60.0]   # positive pans left (+y)
  tilt_limits_deg: [-22.5, 22.5]  # positive tilts down
  slew_deg_s: 60.0
  settle_s: 5.0
base:
  axial_speed_m_s: 0.3
# The robot's own body (and payload) as a box in the gimbal base frame: views whose cone
# hits it are self-occluded (paper, Limitations).
body_keepout:
  min_m: [-1.10, -0.30, -0.70]
  max_m: [0.00, 0.30, -0.10]
