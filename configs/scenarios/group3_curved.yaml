# Paper Group 3 (c) (Section 4.3, Figure 10c): NVTS (Table 2 Xmate7Pro gains), Xmate7Pro +
# 4 ms sensor, F_d = 10 N, v_x = 6.5 mm/s, statistics over t >= 40 s. Paper: mean
# 9.94 N, std 0.48 N, F_pmax 11.62 N (in the window: 'not caused by the overshoot').
# Ours: engineering-plastic dome R 1 m through the cushion, k_e 6e3 N/m, its top under the
# scan's midpoint (the tool climbs 19 deg of it, then descends); start 0.5 mm above (the free-space approach with these gains is
# kp*F_d/B_p = 133 mm/s, notes: start near the surface; at 1 mm the impact alone reaches ~13 N); the 0.65 m scan (x = -0.325 .. +0.325 m, 100 s) runs along base x at
# y = 0.45 m, across the arm's reach (base joint at ~1.3-2 rad) rather than along it: at y = 0
# the arm stretched out (elbow joint4 -> 0, a singularity) and the tool stalled (docs/paper.md).
description: Paper Group 3 (c), engineering-plastic dome R 1 m through the cushion, k_e 6e3 N/m, Xmate7Pro + 4 ms sensor, NVTS
robot: xmate7pro     # configs/robots/xmate7pro.yaml: T_R 7.5 ms, sensor xmate7pro_4ms (noise 0.15 N, docs/paper.md)
environment: curved_engineering_plastic_cushion_r1m
controller: nvts_xmate7pro
plant: pybullet
physics_step_ms: 1.0
links:
  sensor: {delay_ms: 1.0}
  command: {delay_ms: 1.0}
  state: {delay_ms: 1.0}
motion:
  start_height_m: 0.0005
  tangential_velocity_m_s: [0.0065, 0.0, 0.0]
contact_point_m: [-0.32500, 0.45000, 0.30033]
dome_top_offset_m: [0.32500, 0.0]   # the scan crosses the dome's top at mid-run (50 s)
desired_force_N: 10.0
duration_s: 100.0     # the paper gives none: docs/paper.md "Run length"
steady_from_s: 40.0
seed: 1
reference:
  group: 3
  case: c
  mean_N: 9.94
  std_N: 0.48
  max_N: 11.62
  claims: [no_overshoot_xmate, nvts_zero_steady_error]
