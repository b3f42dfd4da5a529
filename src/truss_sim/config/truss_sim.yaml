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
    physics: quasistatic
    max_speed: 0.2
    motor_time_constant: 0.05
    encoder_resolution: 0.0001
    encoder_noise: 0.0
    relative_position_noise: 0.01
    contact_flip_probability: 0.0
    # physics quasistatic only (the MuJoCo backend ignores support_mode .. max_tips_per_step):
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
    # physics mujoco only (truss_sim.dynamics; the quasistatic core ignores these):
    physics_timestep: 0.001
    total_mass: 29.0
    vertex_radius: 0.05
    friction: 0.8
    pid_kp: 50000.0
    pid_ki: 250000.0
    pid_kd: 5000.0
    max_force: 1000.0
    max_following_error: 0.05
    drive_inertia: 1.0
    edge_timeconst: 0.002
    drive_rate: 500.0
    contact_distance: 0.003
    settle_time: 1.0
