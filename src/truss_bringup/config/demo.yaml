# The demo's settings (truss_bringup.demo), given to the simulator and every agent after
# bringup.yaml; --module-param NAME=VALUE wins.
/**/roller_node:
  ros__parameters:
    # Twelve module processes, the simulator, the planner and the recorder share the machine:
    # SCHED_BATCH (truss_util.cpu_policy) lets each process run its rounds without being
    # preempted for every wake-up of another; measured here: 10.3 control cycles per second of
    # sim time against 9.0 with the normal policy (26 rounds per cycle).
    cpu_policy: batch
