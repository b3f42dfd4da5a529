# Health and progress of one agent (roller module or vertex agent), published every control cycle.
uint8 STATE_RUNNING=0        # commanding motion
uint8 STATE_HOLD=1           # holding still (zero motor command) for `reason`

std_msgs/Header header       # stamp: node clock
string agent                 # agent name, e.g. "module_3"
uint64 cycle                 # control cycle counter
uint8 state                  # STATE_RUNNING or STATE_HOLD
string reason                # why it holds; empty when running
uint32 estimation_iterations # ADMM estimation iterations used this cycle
uint32 control_iterations    # ADMM control iterations used this cycle
float64 disagreement         # max |x_i - x_j| over neighbours at the end of the cycle [m/s]
float64 primal_residual      # final primal residual of the control phase
float64 cycle_time           # wall time spent in the cycle [s]
float64 admm_disagreement    # max |x_i - x_j| of the control ADMM copies before the agreement rounds [m/s]
float64 estimation_disagreement  # the same for the shape-estimate copies [m]
float64 scale                # common motion scale the collective applied this cycle (1: unscaled)
float64[] x_dot_ref          # the gait tracking reference of this cycle, row-major n*dim [m/s] (empty: none)
float64 residual             # largest difference of this agent's measurements from the agreed estimate [m]
uint64 dropped_foreign       # ADMM and command messages dropped so far: publisher not an owner of the topic (ROS graph)
uint64 dropped_faulty        # ADMM messages of an owner dropped so far as faulty (bad values, lengths, cycles, replays)
