# The simulated robot: every device of the shipped simulator (a scene is needed: --sim SCENE).
# A profile names a backend per device role; the backend's own options sit beside it, e.g.
#   base: {backend: sim, odometry_drift_per_m: 0.004, gait_overhead_s: 1.0}
# (the sim backends take the fields of culvert_vision.sim.robot.SimOptions).
name: sim
description: the culvert-vision simulator (rendered cameras, drifting odometry, simulated clock)
clock: sim
devices:
  base: {backend: sim}
  pan_tilt: {backend: sim}
  camera1: {backend: sim}
  camera2: {backend: sim}
  lights: {backend: sim}
# Thresholds the safety step checks (left empty: the simulator has no battery or slip).
safety:
  min_battery_percent: null
  max_step_m: null
  max_slip_m: null
  return_battery_percent: null
