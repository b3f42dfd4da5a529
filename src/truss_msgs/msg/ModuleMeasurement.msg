# What one roller module senses (dissertation sec. 4.4): its own encoder and the relative positions
# of the vertices at the other ends of its two tube edges, in a world-aligned frame.
std_msgs/Header header               # stamp: sim (or hardware) time of the sample; frame_id: "world"
uint32 module_id                     # module index (order of modules in the robot description)
uint32 vertex                        # vertex the module sits at
float64 encoder_position             # position of the module along its tube from the tube start [m]
uint32[] neighbour_vertices          # vertex each relative position points to
geometry_msgs/Vector3[] relative_positions  # p[neighbour_vertices[k]] - p[vertex] [m], world-aligned
bool contact                         # true when the module's vertex touches the ground
