# ROKAE Xmate7Pro with a 250 Hz F/T sensor: the paper's Groups 3-4 stack.
name: xmate7pro
description: >
  Xmate7Pro Cartesian velocity interface at 1 kHz (1 ms), first-order lag
  T_R = 7.5 ms (the value with which the paper's Group 4 case c numbers appear,
  notes/paper-equations.md item 6), 4 ms F/T sensor (paper Section 4).
model: xmate7pro
sensor: xmate7pro_4ms
server:
  period_ms: 1.0
  T_R_s: 0.0075
  max_tool_speed_m_s: 0.25
  max_tool_speed_rad_s: 1.0
  force_limit_N: 50.0
  # What the 50 N limit watches: the true contact force at every 1 ms physics step (an
  # ideal joint-torque estimate), acted on at the next control tick; `sensor` would
  # watch the F/T samples instead. Stops brake at stop_decel_m_s2 (default 4 m/s^2).
  # docs/robot_server.md "Stop model" and "Detection".
  force_limit_source: contact
  # An unlock (robot/unlock) is refused until this long after a protective stop. An
  # assumption: ROKAE's xCore SDK example says the controller records diagnostic data
  # for about 10 s after a collision, and motion can restart only after it (the example
  # waits 20 s, then powers on and restarts). docs/robot_server.md "Protective stop and unlock".
  unlock_min_delay_s: 10.0
