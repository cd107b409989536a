# Environment flat_iron_box_shell_long: flat_iron_box_shell (k_e 5e3 N/m, materials.yaml)
# on a plate of half side 0.75 m instead of 0.25 m. Added for the paper scenarios
# (configs/scenarios/group*.yaml, docs/paper.md): a 5-6.5 mm/s scan over 100 s covers
# 0.5-0.65 m from the contact point, far off the default 0.25 m half side.
name: flat_iron_box_shell_long
material:
  name: iron_box_shell
  k_e_N_per_m: 5000.0
  damping_N_s_per_m: 10.0
  friction: 0.2
geometry:
  kind: flat
  half_extent_m: 0.75
