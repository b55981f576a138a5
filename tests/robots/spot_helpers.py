"""Constants of the Spot SDK tests: the stand-in's credentials and a profile with short
horizons, so that faults resolve in seconds."""

USER = "field-operator"
PASSWORD = "Pw-7f3c91d2-never-logged"

FAST = {
    "max_speed_m_s": 2.0,
    "max_lateral_speed_m_s": 1.0,
    "max_yaw_rate_rad_s": 1.0,
    "command_horizon_s": 1.0,
    "renew_every_s": 0.3,
    "poll_s": 0.05,
    "gait_start_s": 0.3,
    "rpc_timeout_s": 0.6,
    "estop_timeout_s": 5.0,
    "max_step_m": 3.0,
}
