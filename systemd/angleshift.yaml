# angleshift configuration: every key, with its default. Units are in the names; every key's
# range and meaning are in docs/configuration.md.
# Validate with: angleshift check-config /etc/angleshift/angleshift.yaml

connection:
  url: udpin:127.0.0.1:14540    # udpin:HOST:PORT | udpout:HOST:PORT | tcp:HOST:PORT | /dev/ttyAMA0,921600
                                # loopback: mavlink-router's endpoint on this board; udpin answers
                                # only the autopilot it locked onto, udpout only hears its peer
  system_id: 1                  # our MAVLink system id (a companion shares the vehicle's)
  component_id: 191             # MAV_COMP_ID_ONBOARD_COMPUTER
  target_system: 0              # the autopilot's system id; 0 = the first autopilot heard
  heartbeat_rate_hz: 1.0
  setpoint_rate_hz: 20.0        # setpoints per second of vehicle time while avoiding
  position_rate_hz: 10.0        # GLOBAL_POSITION_INT asked of the autopilot (a decision each)
  attitude_rate_hz: 20.0
  reconnect_max_s: 10.0         # longest wait between attempts to reopen a failed link

vehicle:
  frame: multirotor             # multirotor | fixed_wing (turns; its autopilot keeps speed, height)
  flavour: auto                 # auto (from the heartbeat) | px4 | ardupilot
  radius_m: 5.0                 # the ownship's protected radius
  velocity_time_constant_s: 0.3 # the autopilot's velocity response; setpoints never imply more
                                # than max_load_factor_g through it
  max_bank_deg: 35.0            # fixed-wing bank limit
  min_airspeed_margin_m_s: 2.0  # fixed-wing airspeed held at least this above min_speed_m_s

limits:
  max_load_factor_g: 0.5        # acceleration normal to the velocity, gravity excluded
  max_speed_m_s: 12.0
  min_speed_m_s: 0.0            # a fixed-wing's minimum airspeed
  max_climb_rate_m_s: 3.0
  max_descent_rate_m_s: 2.0
  max_tangential_accel_m_s2: 3.0

avoidance:
  intruder_radius_m: 10.0       # protected radius given to each track (ADS-B carries none)
  separation_margin_m: 10.0     # added to the protected radius for the tangent flown
  alert_horizon_s: 30.0         # closest approaches further ahead are not yet threats
  alert_confirm_s: 0.5          # a threat must last this long before the vehicle is taken
  alert_confirm_cpa_fraction: 0.1   # ... or this share of its time to closest approach
  clear_hysteresis_s: 2.0       # a threat must be gone this long before it is released
  replan_velocity_tolerance_m_s: 1.5   # an intruder changing velocity by more is re-planned for
  turn_continues_s: 5.0         # a plan is kept through an intruder's turn only if it
                                #   clears it turning on this long
  urgent_replan_s: 3.0          # a threat first heard since the plan, nearer its closest
                                #   approach than this, may be planned for before the 1 s
                                #   re-plan interval is out (0: it waits the interval)
  lost_track_growth_m_s: 1.0    # a track whose reports stop while avoided is avoided on,
                                #   its protected radius growing this fast while unheard
  track_position_sigma_m: 4.1    # 1-sigma horizontal error of a track as your receiver reports it
                                #   (ADS-B NACp 10: 4.1, NACp 9: 12.3, Remote ID's 30 m class: 12.3;
                                #   ADSB_VEHICLE states none, so NACp 10 is assumed): each track is
                                #   a Kalman filter of its reports, and the plan holds while a
                                #   track stays within its uncertainty; 0 with the velocity's:
                                #   tracks taken as exact (only for a simulator's traffic)
  track_velocity_sigma_m_s: 0.4  # 1-sigma velocity error (NACv 3: 0.4)
  track_acceleration_sigma_m_s2: 3.0  # the filter's allowance for an intruder's manoeuvres
  track_acceleration_max_m_s2: 5.0    # the most an intruder accelerates: an unheard filtered
                                      #   track's radius grows by half this times its age squared
  track_time_sigma_s: 0.29      # 1-sigma error of a report's date (ADS-B's whole-second age)
  uncertainty_sigmas: 2.0       # each track's protected radius is widened by this many sigmas
  allow_vertical: false         # also consider climbing or descending over/under
  allow_speed_change: true      # also slow down on course where that changes less (multirotor)
  tie_break: right              # side when both tangents need the same shift (rules of the air)
  recover_load_fraction: 0.5    # turning back toward the course uses this share of the limit
  min_altitude_agl_m: 5.0       # never commanded below this height above home
  altitude_band_m: 10.0         # nor further than this from the avoidance's altitudes
  early_hand_back: true         # hand back before the tangent point once clear of every track
  obstacle_radius_m: 2.0        # protected radius given to each proximity-sensor return

safety:
  state_timeout_s: 0.5          # ownship state older than this: stop commanding at once
  heartbeat_timeout_s: 3.0      # no vehicle heartbeat for this long: stop commanding
  track_timeout_s: 5.0          # a track without a report for this long is dropped
  max_tracks: 100               # beyond this the farthest track is evicted
  max_track_range_m: 20000.0    # tracks farther away are ignored
  max_track_speed_m_s: 350.0    # a report claiming more is rejected
  obstacle_timeout_s: 5.0       # a proximity-sensor return not seen again for this long goes
  max_obstacles: 100            # beyond this the farthest proximity-sensor return goes
  retake_after_pilot_override: false   # after a pilot or GCS mode change, keep off the vehicle
  takeover_timeout_s: 3.0       # the vehicle must show OFFBOARD/GUIDED within this
  follow_tolerance_m_s: 2.0     # avoiding, flown velocity this far off the command (beyond lag) ...
  follow_timeout_s: 2.0         # ... this long: plan again from the flown state
  max_altitude_error_m: 25.0    # fixed-wing further than this from the altitude held: fall back
  airframe_confirm_s: 1.0       # fixed-wing airspeed, altitude or bank outside limits this long
  bank_tolerance_deg: 10.0      # bank beyond vehicle.max_bank_deg by more: a violation
  turn_follow_timeout_s: 4.0    # a turn asked for and not flown this long: a violation
  airframe_fallback: restore    # restore (the mode taken from) | loiter | rtl
  excluded_modes: [LAND, TAKEOFF, RTL, QLAND, AUTOLAND, MANUAL, STABILIZE, ACRO]

traffic:
  ownship_icao: null            # the vehicle's own transponder, e.g. 0x4CA1E2 (dropped)
  ownship_remote_id: null       # the vehicle's own Remote ID, as the log names it (dropped)

logging:
  format: kv                    # kv | json, one line per event on stderr
  level: info                   # debug | info | warning | error
  status_text: true             # STATUSTEXT to the GCS on alerts, avoidance, hand-back
  collision_messages: true      # COLLISION for the threat while it lasts

recording:
  record_tlog: false            # write a rotating tlog of everything received and sent
  directory: ""                 # empty: $LOGS_DIRECTORY (systemd's LogsDirectory=) or ./angleshift-logs
  max_file_bytes: 50000000      # each file at most this many bytes
  max_files: 10                 # the oldest deleted beyond this many

signing:
  key_file: ""                  # MAVLink 2 signing key: 64 hex digits or a passphrase (never on the command line);
                                # a regular file, mode 600 (see docs/signing.md)
  require_signed_commands: false  # refuse unsigned or wrongly signed input (RADIO_STATUS excepted)
  link_id: 0
  state_file: ""                # the last signing timestamp, kept across restarts;
                                # empty: $STATE_DIRECTORY/signing-timestamp (StateDirectory=)
