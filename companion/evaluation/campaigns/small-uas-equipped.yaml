# small-uas with every intruder running the same avoidance (reciprocal encounters): each
# sees the others through the same (here perfect) sensor and turns by the same rules.
name: small-uas-equipped
step_s: 0.1
tail_s: 15
velocity_time_constant_s: 0.3
encounter:
  intruders: [1, 3]
  ownship_speed_m_s: [5, 12]
  ownship_climb_rate_m_s: [-0.5, 0.5]
  ownship_heading_deg: [0, 360]
  intruder_speed_m_s: [3, 15]
  intruder_climb_rate_m_s: [-1.5, 1.5]
  relative_heading_deg: [-180, 180]
  horizontal_miss_m: [0, 40]
  vertical_miss_m: [-10, 10]
  time_to_cpa_s: [25, 32]
  ownship_radius_m: 5
  intruder_radius_m: 10
  altitude_m: 80
  # Every intruder runs the same avoidance, with the same limits: both sides turn at once.
  equipped_share: 1.0
limits:
  max_load_factor_g: 0.5
  max_speed_m_s: 15
  max_climb_rate_m_s: 3
  max_descent_rate_m_s: 2
  max_tangential_accel_m_s2: 3
avoidance:
  separation_margin_m: 10
  alert_horizon_s: 20
  alert_confirm_s: 0.5
metrics:
  # A collision between two small multirotors: well inside the 15 m protected radius.
  small_uas_nmac_horizontal_m: 10
  small_uas_nmac_vertical_m: 5
  risk_ratio_volume: small_uas
