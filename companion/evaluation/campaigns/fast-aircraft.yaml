# A fixed-wing UAS (25-35 m/s, cannot hover) meeting general-aviation traffic (40-80 m/s):
# the protected radius is the NMAC's 500 ft, unequipped misses from 0 to 300 m horizontally
# and within 30 m vertically, and the risk ratio counts the standard 500 ft / 100 ft NMAC.
name: fast-aircraft
step_s: 0.2
tail_s: 20
velocity_time_constant_s: 0.5
encounter:
  intruders: [1, 2]
  ownship_speed_m_s: [25, 35]
  ownship_climb_rate_m_s: [-1, 1]
  ownship_heading_deg: [0, 360]
  intruder_speed_m_s: [40, 80]
  intruder_climb_rate_m_s: [-4, 4]
  relative_heading_deg: [-180, 180]
  horizontal_miss_m: [0, 300]
  vertical_miss_m: [-30, 30]
  time_to_cpa_s: [45, 55]
  ownship_radius_m: 10
  intruder_radius_m: 142.4
  altitude_m: 300
limits:
  max_load_factor_g: 1.0
  min_speed_m_s: 18
  max_speed_m_s: 40
  max_climb_rate_m_s: 5
  max_descent_rate_m_s: 5
  max_tangential_accel_m_s2: 2
avoidance:
  separation_margin_m: 30
  alert_horizon_s: 40
  alert_confirm_s: 1.0
metrics:
  small_uas_nmac_horizontal_m: 50
  small_uas_nmac_vertical_m: 15
  risk_ratio_volume: standard
