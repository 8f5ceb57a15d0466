# The demo through realistic ADS-B: the same head-on encounter, the intruder reported as a
# GNSS transponder's ADS-B reports it, and the service told how accurate that is.
name: demo-noisy
duration_s: 110
step_s: 0.02
velocity_time_constant_s: 0.3
ownship:
  position_m: [0, 0, -30]
  velocity_m_s: [8, 0, 0]
  radius_m: 5
intruders:
  - id: INTRUDER
    position_m: [600, 1, -30]
    velocity_m_s: [-8, 0, 0]
    radius_m: 10
limits:
  max_load_factor_g: 0.5
  max_speed_m_s: 12
  max_climb_rate_m_s: 3
  max_descent_rate_m_s: 2
  max_tangential_accel_m_s2: 3
avoidance:
  separation_margin_m: 10
  alert_horizon_s: 30
  # The receiver's accuracy (NACp 10, NACv 3): each track a Kalman filter of its reports.
  track_position_sigma_m: 4.1
  track_velocity_sigma_m_s: 0.4
mock:
  start: airborne
  # The mock reports the intruder as NACp 10 ADS-B: 1 Hz, 10 m (95 %), late, drop-outs.
  traffic: {sensor: nacp-10}
  mission_m: [[520, 0, -30], [520, 200, -30]]
