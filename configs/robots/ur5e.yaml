# UR5e with its built-in flange F/T sensor at 500 Hz and a 500 Hz (2 ms) control loop.
name: ur5e
description: >
  UR5e speedl at 500 Hz (2 ms), T_R = 20 ms (assumed: the e-Series servo loop is
  faster than the CB3's), built-in 2 ms flange sensor (UR spec ranges).
model: ur5
sensor: ur5e_2ms
server:
  period_ms: 2.0
  T_R_s: 0.02
  max_tool_speed_m_s: 0.25
  max_tool_speed_rad_s: 1.0
  force_limit_N: 50.0
  # What the 50 N limit watches: the true contact force at every 1 ms physics step (an
  # ideal joint-torque estimate), acted on at the next control tick; `sensor` would
  # watch the F/T samples instead. Stops brake at stop_decel_m_s2 (default 4 m/s^2).
  # docs/robot_server.md "Stop model" and "Detection".
  force_limit_source: contact
  # An unlock (`forcehil unlock`, robot/unlock) is refused until this long after a
  # protective stop: UR's dashboard server ("unlock protective stop" fails within 5 s
  # of the stop). docs/robot_server.md "Protective stop and unlock".
  unlock_min_delay_s: 5.0
