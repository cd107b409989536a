# Environment curved_engineering_plastic_polishing_r1m: curved_engineering_plastic_polishing
# (k_e 1.2e4 N/m: the polishing tool of the paper's Group 4 has no cushion) as a dome of
# radius 1.0 m instead of 0.3 m: Group 4 scans 6.5 mm/s for 100 s = 0.65 m horizontally,
# more than a 0.3 m dome's diameter; on R = 1 m with the top under the scan's midpoint
# (scenario dome_top_offset_m) the surface tilts at most 19 deg. Same
# shape as curved_engineering_plastic_cushion_r1m (Groups 2-3). Added for
# configs/scenarios/group4_curved_*.yaml (docs/paper.md).
name: curved_engineering_plastic_polishing_r1m
material:
  name: engineering_plastic_polishing
  k_e_N_per_m: 12000.0
  damping_N_s_per_m: 24.0
  friction: 0.3
geometry:
  kind: curved
  radius_m: 1.0
