# One consensus-ADMM message from an agent to its physical neighbours (dissertation eqs. 4.15-4.17).
# Agents publish it on their own topic; receivers drop messages whose (cycle, phase, iteration)
# is not the round they are waiting for (late or duplicate).
uint8 PHASE_ESTIMATION=0   # shape estimation rounds (sec. 4.4)
uint8 PHASE_CONTROL=1      # motion (x_dot) agreement rounds (sec. 4.5)

builtin_interfaces/Time stamp   # time the vector was computed (node clock)
string sender                   # sender agent name, e.g. "module_3" or "vertex_2"
uint32 sender_id                # sender agent index in the robot description
uint64 cycle                    # control cycle counter of the sender (starts at 0)
uint8 phase                     # PHASE_ESTIMATION or PHASE_CONTROL
uint32 iteration                # ADMM iteration within this cycle and phase (starts at 0)
float64[] x                     # the agent's local copy of the global vector (meaning depends on phase:
                                # stacked vertex positions [m] or vertex velocities [m/s], row-major n*dim)
float64 primal_residual         # ||x_i - mean of neighbours' x|| after this iteration [unit of x]
float64 dual_residual           # ||rho (z_k - z_{k-1})|| after this iteration [unit of x]
bool converged                  # the sender's own residual-based stopping test passed
