# sec. 2.7.4 smoothing study (truss_planner.smoothing)
k5_roll:
  per_roll:
  - 0.062864
  - 0.047081
  - 0.041792
  - 0.039153
  times_s:
  - 1.157
  - 2.022
  - 2.777
  - 3.058
  status:
  - converged
  - converged
  - converged
  - converged
  repeating_cost: 0.031236
  repeating_status: converged
  fraction: 0.4969
  two_roll_period_cost_per_roll: 0.031236
  two_roll_period_status: converged
  dissertation_fraction: 0.46
k5_evert:
  per_roll:
  - 0.200989
  - 0.161769
  - 0.144119
  - 0.132357
  times_s:
  - 1.636
  - 4.266
  - 4.229
  - 10.867
  status:
  - converged
  - converged
  - converged
  - converged
  repeating_cost: 0.074011
  repeating_status: converged
  fraction: 0.3682
  two_roll_period_cost_per_roll: 0.074011
  two_roll_period_status: converged
  dissertation_fraction: 0.51
octahedron_roll:
  per_roll:
  - 0.024764
  - 0.019535
  - 0.017881
  - 0.016985
  times_s:
  - 0.588
  - 2.035
  - 1.933
  - 4.277
  status:
  - converged
  - converged
  - converged
  - converged
  repeating_cost: 0.011959
  repeating_status: converged
  fraction: 0.4829
  two_roll_period_cost_per_roll: 0.011959
  two_roll_period_status: converged
  dissertation_fraction: 0.76
