# Two intruders converge on a multirotor cruising east: one head-on, one crossing from the left.
name: two-intruders
duration_s: 70
step_s: 0.02
velocity_time_constant_s: 0.3
ownship:
  position_m: [0, 0, -60]
  velocity_m_s: [0, 10, 0]
  radius_m: 5
intruders:
  - id: head-on
    position_m: [0, 420, -60]
    velocity_m_s: [0, -9, 0]
    radius_m: 10
  - id: from-left
    position_m: [250, 250, -60]
    velocity_m_s: [-8, 0, 0]
    radius_m: 10
limits:
  max_load_factor_g: 0.6
  max_speed_m_s: 15
avoidance:
  separation_margin_m: 10
  alert_horizon_s: 30
  alert_confirm_s: 0            # act on the first tick a threat is seen
