# Paper Group 4 (b) (Section 4.4, Figure 12b): NVTS+Impc (Table 2 Xmate7Pro gains, Impc row),
# Xmate7Pro + 4 ms sensor with a polishing tool, F_d = 10 N, v_x = 6.5 mm/s (as Group 3), t >= 40 s.
# Paper: mean 10.06 N, std 0.58 N, F_pmax 12.67 N.
# Ours: 15 deg slope of the iron box shell, k_e 5e3 N/m; the tool's vibration (not given by the paper) as a 0.5 N
# 20 Hz sinusoid plus 0.3 N noise (band 100 Hz) along z at the TCP: case (c)
# is the notes' item 6 (1 N at 20 Hz + 0.65 N near NVTS's margin at k_e 1.2e4, T_R 7.5 ms);
# cases (a), (b) half the sinusoid and half the noise (the paper: the disturbance grows with the
# surface's complexity). Start and scan path as Group 3 (y = 0.45 m, downhill).
description: Paper Group 4 (b), 15 deg slope of the iron box shell, k_e 5e3 N/m, Xmate7Pro + polishing vibration, NVTS+Impc
robot: xmate7pro     # configs/robots/xmate7pro.yaml: T_R 7.5 ms, sensor xmate7pro_4ms (noise 0.15 N, docs/paper.md)
environment: slope_iron_box_shell_long
controller: nvts_impc_xmate7pro
plant: pybullet
physics_step_ms: 1.0
links:
  sensor: {delay_ms: 1.0}
  command: {delay_ms: 1.0}
  state: {delay_ms: 1.0}
motion:
  start_height_m: 0.0005
  tangential_velocity_m_s: [-0.0065, 0.0, 0.0]
contact_point_m: [0.32500, 0.45000, 0.30033]
disturbance:
  enabled: true
  sine_amplitude_N: [0.5]
  sine_frequency_Hz: [20.0]
  noise_std_N: [0.0, 0.0, 0.3]
  noise_band_Hz: 100.0
desired_force_N: 10.0
duration_s: 100.0     # the paper gives none: docs/paper.md "Run length"
steady_from_s: 40.0
seed: 1
reference:
  group: 4
  case: b
  mean_N: 10.06
  std_N: 0.58
  max_N: 12.67
  claims: []
