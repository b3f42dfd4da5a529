# The demo's settings (truss_bringup.demo), given to the simulator and every module after
# bringup.yaml; --module-param NAME=VALUE wins.
/**/roller_node:
  ros__parameters:
    # A 0.005 m/s disagreement tolerance with roller_node's 6 control rounds per cycle. With
    # roller_node's 0.002 m/s most holds are a control consensus that misses the tolerance by a
    # little (median of the failing disagreements 0.0026 m/s) and the default goal took 443 s of
    # sim time; 0.005 m/s is 0.5 mm per 0.1 s cycle between neighbours' copies, well inside the
    # barrier buffers of the control problem (roller_node.control_problem.ControlSettings).
    # 12 rounds per cycle (tried) slow the cycle to about 5 Hz on this machine, and the shape
    # estimate then lags the rolling body.
    consensus_tol: 0.005
