# The collective's settings (truss_bringup.bringup, the demo), on top of each node's defaults
# (share/<package>/config/<node>.yaml); --sim-param / --module-param NAME=VALUE win.
/truss_sim:
  ros__parameters:
    # 'sliding' feet (minimal contact, sec. 2.4.3): with 'pinned' feet the simulator refuses
    # every step in which an edge between two feet changes by even 1e-9 m, which the modules'
    # independent PIDs cannot guarantee; roller_node itself commands the feet to stay put.
    support_mode: sliding
    publish_clock: true
    # Lighter simulator output for a collective on few cores (every module wakes up for each
    # /clock and measurement message): 20 steps/s, measurements and state at 10 Hz, markers at
    # 0.2 Hz.
    step_rate: 20.0
    measurement_every: 2
    state_every: 2
    markers_every: 100
