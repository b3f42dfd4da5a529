# A gait primitive or a sequence of them as a timed schedule (dissertation sec. 2.7).
# Configurations are stacked row-major: configurations[(k*n_vertices + i)*dim + j] is coordinate j
# of vertex i at knot k.
std_msgs/Header header             # stamp: start time of knot 0; frame_id: "world"
string name                        # primitive name, e.g. "octahedron_roll"
uint64 sequence                    # increasing schedule counter of the sender
uint32 dim                         # 2 or 3
uint32 n_vertices                  # vertices per configuration
uint32 n_knots                     # number of configurations
float64[] configurations           # n_knots*n_vertices*dim vertex positions [m], world frame
float64[] times                    # n_knots times of the knots, relative to header.stamp [s]
uint32 support_size                # vertices per support polygon (dim for 3D, 2 for 2D)
uint32[] support                   # n_knots*support_size vertex indices in contact at each knot
uint32[] tip_knots                 # knot indices at which the robot tips onto the next support
int32[] node_correspondence        # vertex i of the end configuration plays the role of vertex
                                   # node_correspondence[i] of the start configuration
float64 cost                       # optimised cost of the primitive (eq. 2.30)
