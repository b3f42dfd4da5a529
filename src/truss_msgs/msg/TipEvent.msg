# The simulated body tipped over a support edge (dissertation sec. 2.4.3).
std_msgs/Header header             # stamp: sim time of the tip
uint32[] old_support               # support vertices before the tip
uint32[] new_support               # support vertices after the tip
uint32[] pivot                     # the two vertices of the support edge the body rotated about
float64 angle                      # rotation angle about the pivot edge [rad]
geometry_msgs/Point center_of_mass # centre of mass after the tip [m]
