# What a vertex of a linear-actuator truss senses (dissertation sec. 4.4): the lengths of its incident
# actuators and the relative positions of the vertices at their other ends, world-aligned.
std_msgs/Header header               # stamp: sample time; frame_id: "world"
uint32 vertex                        # vertex index
uint32[] edge_ids                    # incident edge (actuator) indices
float64[] actuator_lengths           # measured length of each incident actuator [m]
uint32[] neighbour_vertices          # vertex at the other end of each incident edge
geometry_msgs/Vector3[] relative_positions  # p[neighbour_vertices[k]] - p[vertex] [m], world-aligned
bool contact                         # true when the vertex touches the ground
