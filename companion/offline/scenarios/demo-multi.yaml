# The multi-intruder demo: a mission east at 8 m/s, one intruder head-on, one crossing from
# the left, one overtaking slowly from behind the right shoulder.
name: demo-multi
duration_s: 120
step_s: 0.02
velocity_time_constant_s: 0.3
ownship:
  position_m: [0, 0, -40]
  velocity_m_s: [0, 8, 0]
  radius_m: 5
intruders:
  - id: HEADON
    position_m: [2, 560, -40]
    velocity_m_s: [0, -7, 0]
    radius_m: 10
  - id: CROSSING
    position_m: [260, 300, -40]
    velocity_m_s: [-7, 0, 0]
    radius_m: 10
  - id: SLOW
    position_m: [-20, 320, -40]
    velocity_m_s: [0, 2, 0]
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
  mission_m: [[0, 700, -40]]
