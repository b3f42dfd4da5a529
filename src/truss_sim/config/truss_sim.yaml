# Default parameters of truss_sim (the simulator node):
# the values the node declares.
# Installed as share/truss_sim/config/truss_sim.yaml; start the node with
#   truss_sim --ros-args --params-file <this file> [-p name:=value ...]
# (later files and -p win). Ranges and descriptions: the node module's PARAMS.
/**:
  ros__parameters:
    robot: octahedron
    robot_file: ''
    step_rate: 50.0
    real_time_factor: 1.0
    publish_clock: true
    seed: 0
    command_timeout: 0.5
    measurement_every: 1
    state_every: 1
    markers_every: 5
    frame_id: world
    executor: events
    max_speed: 0.2
    motor_time_constant: 0.05
    encoder_resolution: 0.0001
    encoder_noise: 0.0
    relative_position_noise: 0.01
    contact_flip_probability: 0.0
    support_mode: pinned
    tipping: true
    length_tolerance: 1.0e-09
    strain_max: 0.002
    max_newton_iterations: 30
    rcond_min: 1.0e-10
    min_edge_length: 0.05
    max_vertex_step: 0.25
    contact_tolerance: 1.0e-06
    com_tolerance: 1.0e-09
    max_tips_per_step: 10
