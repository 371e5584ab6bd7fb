# A push the simulator applied to the pendulum (its record for the analysis).

# stamp = when it acted
std_msgs/Header header
# the change of the pendulum state [rad], [rad/s]
float64 delta_phi
float64 delta_phi_dot
