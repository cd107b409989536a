# Paper Group 2 (a) (Section 4.2, Figure 8a): NVTS (Table 2 UR5 gains), UR5 + 50 ms sensor,
# F_d = 10 N, v_x = 5 mm/s, statistics over t >= 40 s. Paper: mean 10.04 N, std 0.25 N,
# F_pmax 15.93 N (the contact overshoot, so compared with our whole-run peak).
# Ours: flat iron box shell, k_e 5e3 N/m; start 2 mm above (as default.yaml; notes: 1-3 mm);
# the 0.5 m scan (x = -0.25 .. +0.25 m, 100 s) runs along base x at y = 0.45 m, across the
# arm's reach as Groups 3-4 (along it, from 0.31 m, the arm was near-stretched at 0.71 m).
description: Paper Group 2 (a), flat iron box shell, k_e 5e3 N/m, UR5 + 50 ms sensor, NVTS
robot: ur5
environment: flat_iron_box_shell_long
controller: nvts_ur5
plant: pybullet
physics_step_ms: 1.0
links:
  sensor: {delay_ms: 1.0}
  command: {delay_ms: 1.0}
  state: {delay_ms: 1.0}
motion:
  start_height_m: 0.002
  tangential_velocity_m_s: [0.005, 0.0, 0.0]
contact_point_m: [-0.25000, 0.45000, 0.29813]
desired_force_N: 10.0
duration_s: 100.0     # the paper gives none: docs/paper.md "Run length"
steady_from_s: 40.0
seed: 1
reference:
  group: 2
  case: a
  mean_N: 10.04
  std_N: 0.25
  max_N: 15.93
  claims: [ur5_overshoot_at_contact, nvts_zero_steady_error]
