# Paper Group 2 (c) (Section 4.2, Figure 8c): NVTS (Table 2 UR5 gains), UR5 + 50 ms sensor,
# F_d = 10 N, v_x = 2 mm/s, statistics over t >= 40 s. Paper: mean 9.91 N, std 0.35 N,
# F_pmax 14.07 N (the contact overshoot, so compared with our whole-run peak).
# Ours: engineering-plastic dome R 1 m through the cushion, k_e 6e3 N/m; start 2 mm above (as default.yaml; notes: 1-3 mm);
# the dome's top under the scan's midpoint; the 0.2 m scan (x = -0.1 .. +0.1 m, 100 s) runs
# along base x at y = 0.45 m, across the arm's reach as Groups 3-4.
description: Paper Group 2 (c), engineering-plastic dome R 1 m through the cushion, k_e 6e3 N/m, UR5 + 50 ms sensor, NVTS
robot: ur5
environment: curved_engineering_plastic_cushion_r1m
controller: nvts_ur5
plant: pybullet
physics_step_ms: 1.0
links:
  sensor: {delay_ms: 1.0}
  command: {delay_ms: 1.0}
  state: {delay_ms: 1.0}
motion:
  start_height_m: 0.002
  tangential_velocity_m_s: [0.002, 0.0, 0.0]
contact_point_m: [-0.10000, 0.45000, 0.29813]
dome_top_offset_m: [0.10000, 0.0]   # the scan crosses the dome's top at mid-run (50 s)
desired_force_N: 10.0
duration_s: 100.0     # the paper gives none: docs/paper.md "Run length"
steady_from_s: 40.0
seed: 1
reference:
  group: 2
  case: c
  mean_N: 9.91
  std_N: 0.35
  max_N: 14.07
  claims: [ur5_overshoot_at_contact, nvts_zero_steady_error]
