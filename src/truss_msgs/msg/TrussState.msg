# The true (simulated) or estimated state of the whole truss, for analysis and visualisation.
std_msgs/Header header             # stamp: sim time; frame_id: "world"
string robot                       # robot name from the description
uint64 step                        # simulator step counter
uint32 dim                         # 2 or 3
float64[] positions                # n*dim vertex positions [m], row-major
uint32[] edges                     # m*2 vertex index pairs
float64[] edge_lengths             # m edge lengths [m]
float64[] module_positions         # position of each module along its tube [m] (empty for LAR)
float64[] tube_lengths             # total length of each tube [m] (empty for LAR)
uint32[] support                   # vertices in ground contact
geometry_msgs/Point center_of_mass # centre of mass [m] (eq. 2.22)
uint32 tip_count                   # tips since the start or the last reset
