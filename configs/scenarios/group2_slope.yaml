# Paper Group 2 (b) (Section 4.2, Figure 8b): NVTS (Table 2 UR5 gains), UR5 + 50 ms sensor,
# F_d = 10 N, v_x = 5 mm/s, statistics over t >= 40 s. Paper: mean 10.12 N, std 0.26 N,
# F_pmax 14.76 N (the contact overshoot, so compared with our whole-run peak).
# Ours: 15 deg slope of the iron box shell, k_e 5e3 N/m, scanned DOWNHILL (-x; the paper gives
# no direction): the paper's slope peak (14.76 N) is below its flat one (15.93 N), and the scan
# starts at first contact, while the force is still rising; uphill, the surface climbs
# 5 mm/s * tan 15 deg = 1.34 mm/s under the tool (k_e * 1.34 mm/s = 6.7 N/s on top of the approach
# overshoot) and the peak reached 20.6 N (T_R 100 ms; 20.9 N at 50 ms); downhill it is 14.1 N.
# Start 2 mm above (as default.yaml; notes: 1-3 mm); the 0.5 m scan (x = +0.25 .. -0.25 m,
# 100 s) runs along base x at y = 0.45 m, across the arm's reach. The tool stays vertical
# (tool_axis vertical): the paper controls the vertical force at a horizontal velocity (4.2).
description: Paper Group 2 (b), 15 deg slope of the iron box shell scanned downhill, k_e 5e3 N/m, UR5 + 50 ms sensor, NVTS
robot: ur5
environment: slope_iron_box_shell_long
controller: nvts_ur5
plant: pybullet
physics_step_ms: 1.0
links:
  sensor: {delay_ms: 1.0}
  command: {delay_ms: 1.0}
  state: {delay_ms: 1.0}
motion:
  start_height_m: 0.002
  tangential_velocity_m_s: [-0.005, 0.0, 0.0]
contact_point_m: [0.25000, 0.45000, 0.29813]
desired_force_N: 10.0
duration_s: 100.0     # the paper gives none: docs/paper.md "Run length"
steady_from_s: 40.0
seed: 1
reference:
  group: 2
  case: b
  mean_N: 10.12
  std_N: 0.26
  max_N: 14.76
  claims: [ur5_overshoot_at_contact, nvts_zero_steady_error]
