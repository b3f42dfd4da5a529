# Default parameters of admm_node (one vertex agent per vertex, in the namespace vertex_<i>):
# the values the node declares.
# Installed as share/admm_node/config/admm_node.yaml; start the node with
#   admm_node --ros-args --params-file <this file> [-p name:=value ...]
# (later files and -p win). Ranges and descriptions: the node module's PARAMS.
/**:
  ros__parameters:
    robot: octahedron_lar
    vertex: 0
    rate: 10.0
    estimation: relative_positions
    estimation_iterations: 6
    control_iterations: 12
    agreement: true
    agreement_method: auto
    verdict_rounds: -1
    consensus_tol: 0.002
    residual_stop: 0.06
    estimate_prior: 16.0
    prior_gate: 0.05
    max_speed: 0.1
    speed_margin: 0.9
    max_vertex_speed: 0.3
    teleop_timeout: 0.5
    command_accel: 0.05
    gait_gain: 1.0
    anchor_mode: one_foot
    estimate_lead: 1.0
    predict: true
    anchor_settle_cycles: 20
    est_alpha_p: 0.5
    est_alpha_r: 10.0
    ctl_alpha_p: 0.25
    ctl_alpha_r: 10.0
    cost: rate
    k: 1.0
    w_edge: 1.0
    w_edge_tracking: 0.01
    w_track: 1.0
    barrier_gamma: 2.0
    feet: pinned
    timeout: 0.5
    liveliness_lease: 0.5
    cycle_window: 5
    fault_hold: 0.5
    # who may command: node names (relative ones in the collective namespace); ['*']: anyone
    command_publishers: ['truss_planner']     # planner/task, planner/gait
    teleop_publishers: ['*']                  # this agent's cmd_vel (e.g. ['teleop_keyboard'])
    measurement_timeout: 1.0
    max_rate: 0.5
    command_period: 0.1
    sync_commands: true
    command_lead: 0.05
    overrun_stop: 2.0
    executor: events
    cpu_policy: normal
    length_reference: auto
    length_gain: 2.0
    shape_blend: 0.05
    command_max_age: 3.0
