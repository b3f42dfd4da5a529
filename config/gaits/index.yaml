# gait primitives in this directory (written by truss_planner.gaits_cli)
octahedron_iso_roll:
  file: octahedron_iso_roll.yaml
  robot: octahedron
  rolls: 2
  knots: 81
  cost: 0.064815
  length_ratio: 2.521
  status: converged
  iterations: 28
  time_s: 19.408
  max_violation: 1.2280190198055152e-09
