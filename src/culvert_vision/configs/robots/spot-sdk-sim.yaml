# A Spot walked through Boston Dynamics' Python SDK (the [spot] extra), with the simulator's
# cameras, gimbal and lights: they render the scene (--sim SCENE) from the base's odometry.
# As shipped it talks to the stand-in robot for a rehearsal on one machine:
#   culvert-vision spot stand-in            # 127.0.0.1:50051, writes spot-standin/ca.pem
#   export BOSDYN_CLIENT_USERNAME=... BOSDYN_CLIENT_PASSWORD=...   # as the stand-in prints
#   culvert-vision inspect --robot spot-sdk-sim --sim smoke --out runs
# For a real Spot copy this file and set host (and port and ca_file behind a payload port).
# Credentials are never read from a profile: only from the two variables above.
# Every base option, with its unit: culvert_vision/robots/spot_sdk/config.py (SpotSdkConfig).
name: spot-sdk-sim
description: Spot through the Boston Dynamics SDK; simulated cameras, gimbal and lights
clock: wall
devices:
  base:
    backend: spot-sdk
    host: 127.0.0.1
    port: 50051
    ca_file: spot-standin/ca.pem   # relative to the current directory; omit for a real Spot
    take_lease: false              # true: take the body lease from the tablet
    estop: register                # or require-external: an operator's E-Stop must be active
    max_speed_m_s: 0.3             # the rig's axial speed in the culvert
    max_lateral_speed_m_s: 0.15
    max_yaw_rate_rad_s: 0.4
    command_horizon_s: 2.0         # watchdog: each trajectory ends this long after it is sent
    renew_every_s: 0.5
    max_lateral_m: 0.25            # off the culvert axis (1.2 m pipe): a fault
    safe_state: stop               # stand still after a fault (sit: into the invert's water)
  pan_tilt: {backend: sim}
  camera1: {backend: sim}
  camera2: {backend: sim}
  lights: {backend: sim}
# Thresholds of the safety checks (the base reads these, not options of its own).
safety:
  min_battery_percent: 30
  max_step_m: 3.0
  max_slip_m: 0.3
