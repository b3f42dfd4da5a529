# Default parameters of planner_node (the truss_planner node):
# the values the node declares.
# Installed as share/truss_planner/config/planner_node.yaml; start the node with
#   planner_node --ros-args --params-file <this file> [-p name:=value ...]
# (later files and -p win). Ranges and descriptions: the node module's PARAMS.
/**:
  ros__parameters:
    robot: k5
    mode: greedy
    objective: '2.29'
    com_step: 0.01
    period: 0.5
    schedule: retimed
    max_actuator_speed: 0.1
    max_vertex_speed: 0.3
    max_accel: 0.5
    speed_margin: 0.9
    tip_approach_knots: 0
    tip_approach_factor: 1.0
    greedy_output: schedule
    horizon: 60
    margin_length: -1.0
    margin_collision: -1.0
    margin_angle: -1.0
    margin_rigidity: -1.0
    reach_tolerance: 0.02
    schedule_timeout: 2.0
    # waypoints: (no default)
    bounds: [-10.0, -10.0, 10.0, 10.0]
    # obstacles: (no default)
    gait: ''
    goal_tolerance: 0.001
    start_tolerance: 0.01
    state_wait: 2.0
    deviation_tolerance: 0.05
    cpu_policy: normal
