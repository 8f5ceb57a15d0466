# A small multirotor cruising north at 10 m/s meets an intruder head-on.
name: head-on
duration_s: 60
step_s: 0.02
velocity_time_constant_s: 0.3
ownship:
  position_m: [0, 0, -50]
  velocity_m_s: [10, 0, 0]
  radius_m: 5
intruders:
  - id: intruder
    position_m: [400, 0.5, -50]
    velocity_m_s: [-8, 0, 0]
    radius_m: 10
limits:
  max_load_factor_g: 0.5
  max_speed_m_s: 15
  max_climb_rate_m_s: 3
  max_descent_rate_m_s: 2
  max_tangential_accel_m_s2: 3
avoidance:
  separation_margin_m: 10
  alert_horizon_s: 30
  alert_confirm_s: 0            # act on the first tick a threat is seen
