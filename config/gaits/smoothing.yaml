# sec. 2.7.4 smoothing study (truss_planner.smoothing)
k5_roll:
  per_roll:
  - 0.062864
  - 0.047081
  - 0.041792
  - 0.039153
  times_s:
  - 2.341
  - 16.413
  - 20.002
  - 24.824
  status:
  - converged
  - converged
  - converged
  - converged
  repeating_cost: 0.031236
  repeating_status: converged
  fraction: 0.4969
  dissertation_fraction: 0.46
k5_evert:
  per_roll:
  - 0.200989
  - 0.161769
  - 0.144119
  - 0.132357
  times_s:
  - 2.0
  - 14.21
  - 8.645
  - 29.913
  status:
  - converged
  - converged
  - converged
  - converged
  repeating_cost: 0.074011
  repeating_status: converged
  fraction: 0.3682
  dissertation_fraction: 0.51
octahedron_roll:
  per_roll:
  - 0.024764
  - 0.019535
  - 0.017881
  - 0.016985
  times_s:
  - 2.359
  - 5.916
  - 3.45
  - 4.729
  status:
  - converged
  - converged
  - converged
  - converged
  repeating_cost: 0.011959
  repeating_status: converged
  fraction: 0.4829
  dissertation_fraction: 0.76
