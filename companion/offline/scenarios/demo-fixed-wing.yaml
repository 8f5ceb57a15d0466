# A fixed-wing flying a mission east at 22 m/s and 100 m meets another aircraft head-on at
# 25 m/s, both with a 100 m protected radius between them: the service gives the turn, the
# autopilot keeps the airspeed (15-28 m/s) and the height. Fly it on either autopilot:
#   angleshift demo --scenario demo-fixed-wing --flavour ardupilot
name: demo-fixed-wing
duration_s: 100
step_s: 0.02
velocity_time_constant_s: 1.0
ownship:
  position_m: [0, 0, -100]
  velocity_m_s: [0, 22, 0]
  radius_m: 10
intruders:
  - id: TRAFFIC
    position_m: [5, 1700, -100]
    velocity_m_s: [0, -25, 0]
    radius_m: 90
limits:
  max_load_factor_g: 1.0
  max_speed_m_s: 28
  min_speed_m_s: 15
  max_climb_rate_m_s: 3
  max_descent_rate_m_s: 2
  max_tangential_accel_m_s2: 2
avoidance:
  separation_margin_m: 15
  alert_horizon_s: 40
mock:
  start: airborne
  frame: fixed_wing
  max_bank_deg: 35
  mission_m: [[0, 1900, -100], [1500, 1900, -100]]
  time_constant_s: 1.0
