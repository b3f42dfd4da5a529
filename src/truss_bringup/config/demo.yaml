# The demo's settings (truss_bringup.demo), given to the simulator and every agent after
# bringup.yaml; --module-param NAME=VALUE wins.
/**/roller_node:
  ros__parameters:
    # Twelve module processes, the simulator, the planner and the recorder share the machine:
    # SCHED_BATCH (truss_util.cpu_policy) lets each process run its rounds without being
    # preempted for every wake-up of another; measured here: 10.3 control cycles per second of
    # sim time against 9.0 with the normal policy (26 rounds per cycle).
    cpu_policy: batch
/**/truss_planner:
  ros__parameters:
    # The planner's greedy horizons take seconds of CPU each (the 36-module robot's up to 20 s);
    # SCHED_IDLE gives them only the CPU time the collective leaves, so the collective's
    # container is not starved between control cycles while a horizon is computed.
    cpu_policy: idle
