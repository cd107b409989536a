# Environment slope_iron_box_shell_long: slope_iron_box_shell (15 deg, k_e 5e3 N/m) on a
# plate of half side 0.75 m instead of 0.25 m, so a 100 s scan at 5-6.5 mm/s (0.5-0.65 m
# from the contact point) stays on it
# (added for configs/scenarios/group*.yaml, docs/paper.md).
name: slope_iron_box_shell_long
material:
  name: iron_box_shell
  k_e_N_per_m: 5000.0
  damping_N_s_per_m: 10.0
  friction: 0.2
geometry:
  kind: slope
  angle_deg: 15.0
  half_extent_m: 0.75
