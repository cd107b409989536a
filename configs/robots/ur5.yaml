# UR5 (CB3) with a 20 Hz external F/T sensor: the paper's Groups 1-2 stack.
# server fields: services/robot_server/config.py RobotServerConfig.
name: ur5
description: >
  UR5 CB3 speedl interface at 125 Hz (8 ms), first-order velocity lag T_R = 100 ms
  (paper eq. 26; inside the notes' range 20-200 ms, notes/paper-equations.md), 50 ms
  F/T sensor (paper Section 4). Not 50 ms: the emulated loop carries ~35 ms more lag
  than the notes' model (the sensor's 8 Hz anti-alias filter ~28 ms, the 8 ms speedl
  period, 3 x 1 ms links), which at T_R 50 ms is past the critical latency for
  k_e >= 6e3 (notes: 10 ms at 8e3) and turned the paper's stable leather (8e3) and
  dome (6e3) cases into bouncing limit cycles; at T_R 100 ms the critical latency is
  ~40 ms at 8e3 and the Group 2 statistics still match (docs/paper.md).
model: ur5
sensor: ur5_50ms
server:
  period_ms: 8.0
  T_R_s: 0.1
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
