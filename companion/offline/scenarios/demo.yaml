# The demo: a small multirotor flying a mission north at 8 m/s meets an intruder head-on.
name: demo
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
mock:
  start: airborne
  mission_m: [[520, 0, -30], [520, 200, -30]]
