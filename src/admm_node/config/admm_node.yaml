# Default parameters of admm_node (one vertex agent per vertex, in the namespace vertex_<i>):
# the values the node declares.
# Installed as share/admm_node/config/admm_node.yaml; start the node with
#   admm_node --ros-args --params-file <this file> [-p name:=value ...]
# (later files and -p win). Ranges and descriptions: the node module's PARAMS.
/**:
  ros__parameters:
    robot: octahedron_lar
    vertex: 0
    rate: 5.0
    estimation: relative_positions
    estimation_iterations: 200
    control_iterations: 300
    est_alpha_p: 0.5
    est_alpha_r: 10.0
    ctl_alpha_p: 0.25
    ctl_alpha_r: 10.0
    cost: rate
    k: 1.0
    feet: pinned
    timeout: 0.5
    liveliness_lease: 0.5
    measurement_timeout: 1.0
    max_rate: 0.5
    command_period: 0.1
    executor: events
    cpu_policy: normal
    command_max_age: 3.0
