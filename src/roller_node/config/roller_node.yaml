# Default parameters of roller_node (one per module, in the namespace module_<i>):
# the values the node declares.
# Installed as share/roller_node/config/roller_node.yaml; start the node with
#   roller_node --ros-args --params-file <this file> [-p name:=value ...]
# (later files and -p win). Ranges and descriptions: the node module's PARAMS.
/**:
  ros__parameters:
    robot_file: ''
    module_id: 0
    cycle_rate: 10.0
    estimate_method: flooded
    est_iterations: 4
    est_catchup_iterations: 12
    ctrl_iterations: 10
    agreement: true
    agreement_method: auto
    estimate_lead: 1.0
    residual_stop: 0.06
    speed_margin: 0.9
    est_alpha_p: 1.0
    est_alpha_r: 10.0
    ctrl_alpha_p: 0.3
    ctrl_alpha_r: 3.0
    consensus_tol: 0.002
    verdict_rounds: -1
    pid_kp: 0.0                               # feed-forward of the agreed rate only:
    pid_ki: 0.0                               # a position correction crosses limits (docs)
    pid_kd: 0.0
    pid_tau_d: 0.0
    max_speed: 0.1
    max_vertex_speed: 0.3
    teleop_timeout: 0.5
    command_max_age: 1.0
    measurement_timeout: 0.5
    measurement_timeout_wall: 2.0
    neighbour_timeout: 0.5
    sync_commands: true
    command_lead: 0.05
    overrun_stop: 2.0
    round_timeout: 0.5
    cycle_window: 5
    fault_hold: 0.5
    # who may command: node names (relative ones in the collective namespace); ['*']: anyone
    command_publishers: ['truss_planner']     # planner/task, planner/gait
    teleop_publishers: ['*']                  # this agent's cmd_vel (e.g. ['teleop_keyboard'])
    w_edge: 1.0
    w_edge_tracking: 0.01
    w_track: 1.0
    command_accel: 0.05
    gait_gain: 1.0
    gait_lag_tol: 0.1                         # [m] the schedule waits for a robot behind it
    executor: events
    cpu_policy: normal
    safety_filter: true
    barrier_gamma: 2.0
    buffer_rigidity: 0.006
