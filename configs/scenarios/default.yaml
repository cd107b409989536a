# The default scenario: the paper's Group 2 flat case (Section 4.2) on an emulated UR5,
# the same rig and task as group2_flat.yaml: UR5 CB3 (8 ms control) with a 50 ms F/T
# sensor, NVTS with Table 2's UR5 gains, F_d = 10 N, v_x = 5 mm/s on the shell of an iron
# box (a plate long enough for the 100 s scan), statistics over t >= 40 s.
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
