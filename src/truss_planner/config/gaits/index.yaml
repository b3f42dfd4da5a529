# gait primitives in this directory (written by truss_planner.gaits_cli)
octahedron_iso_roll_margins:
  file: octahedron_iso_roll_margins.yaml
  robot: octahedron
  rolls: 2
  knots: 81
  cost: 0.064819
  length_ratio: 2.5245
  status: converged
  iterations: 26
  time_s: 1.238
  max_violation: 1.0582645870726992e-12
k5_roll_margins:
  file: k5_roll_margins.yaml
  robot: k5
  rolls: 1
  knots: 41
  cost: 0.067861
  length_ratio: 3.1559
  status: converged
  iterations: 26
  time_s: 0.55
  max_violation: 2.0355418739459452e-13
octahedron_iso_roll:
  file: octahedron_iso_roll.yaml
  robot: octahedron
  rolls: 2
  knots: 81
  cost: 0.064815
  length_ratio: 2.521
  status: converged
  iterations: 28
  time_s: 2.849
  max_violation: 8.165657936279325e-09
k5_roll:
  file: k5_roll.yaml
  robot: k5
  rolls: 1
  knots: 41
  cost: 0.062864
  length_ratio: 2.8505
  status: converged
  iterations: 6
  time_s: 1.664
  max_violation: 4.440892098500626e-16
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
  time_s: 0.34
  max_violation: 1.518385417398349e-11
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
  time_s: 0.411
  max_violation: 8.673617379884035e-18
  dissertation:
    cost: 0.025
    ratio: 1.58
    time_s: 166.0
  cost_diff_percent: -0.94
icosahedron_lar_roll:
  file: icosahedron_lar_roll.yaml
  robot: icosahedron_lar
  rolls: 1
  knots: 41
  cost: 0.008039
  length_ratio: 1.2344
  status: converged
  iterations: 3
  time_s: 0.309
  max_violation: 1.1102230246251565e-16
