# A task-space command broadcast by the planner (dissertation secs. 2.6.1, 4.5).
uint8 KIND_COM_VELOCITY=0    # move the centre of mass with velocity `value` [m/s]
uint8 KIND_NODE_VELOCITY=1   # move vertex `target` with velocity `value` [m/s]
uint8 KIND_NODE_POSITION=2   # move vertex `target` to position `value` [m] within `duration`
uint8 KIND_HOLD=3            # hold still (zero velocity everywhere)

std_msgs/Header header       # stamp: time the command was issued; frame_id: "world"
uint64 sequence              # increasing command counter of the sender
uint8 kind                   # one of the KIND_* constants
int32 target                 # vertex index for node commands, -1 otherwise
geometry_msgs/Vector3 value  # velocity [m/s] or position [m] (world frame), by kind
float64 duration             # how long the command is valid [s]; 0 = until replaced
bool allow_tip               # the motion is meant to tip the robot over a support edge (greedy steps):
                             # receivers do not keep the centre of mass over the feet
