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
  time_s: 5.829
  max_violation: 1.228019463894725e-09
k5_roll:
  file: k5_roll.yaml
  robot: k5
  rolls: 1
  knots: 41
  cost: 0.062864
  length_ratio: 2.8505
  status: converged
  iterations: 6
  time_s: 0.534
  max_violation: 0.0
  dissertation:
    cost: 0.062
    ratio: 2.85
    time_s: 134.0
  cost_diff_percent: 1.39
k5_evert:
  file: k5_evert.yaml
  robot: k5
  rolls: 1
  knots: 41
  cost: 0.200989
  length_ratio: 3.1113
  status: converged
  iterations: 8
  time_s: 0.64
  max_violation: 1.5743184533789645e-11
  dissertation:
    cost: 0.198
    ratio: 3.11
    time_s: 127.0
  cost_diff_percent: 1.51
octahedron_roll:
  file: octahedron_roll.yaml
  robot: octahedron_lar
  rolls: 1
  knots: 41
  cost: 0.024764
  length_ratio: 1.5846
  status: converged
  iterations: 6
  time_s: 0.822
  max_violation: 0.0
  dissertation:
    cost: 0.025
    ratio: 1.58
    time_s: 166.0
  cost_diff_percent: -0.94
