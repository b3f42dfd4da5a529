# Velocity command for one motor: a roller module (velocity along its tube) or a linear actuator
# of a truss (length rate of one edge).
uint8 KIND_ROLLER=0            # motor_id is a module index, velocity is ds/dt along the tube
uint8 KIND_LINEAR_ACTUATOR=1   # motor_id is an edge index, velocity is dL/dt

std_msgs/Header header         # stamp: time the command was computed (node clock)
uint8 kind                     # KIND_ROLLER or KIND_LINEAR_ACTUATOR
uint32 motor_id                # module index or edge index
float64 velocity               # commanded velocity [m/s]; 0 while holding
bool hold                      # true: the sender is holding (velocity is 0) for the reason below
string reason                  # why the sender holds; empty when running
builtin_interfaces/Time apply_at  # when the motor takes this command (node clock); 0: on arrival.
                               # The commands of one control cycle carry the cycle's end, so the
                               # motors of the collective switch together
