# Deviation of the pendulum from the nominal state at one nominal impact.
# Mirrored through phi -> -phi on the RIGHT side, so that a positive delta_phi means a larger
# amplitude on either side: delta = s(t_i) - s_nominal(t_i) on the LEFT, and the same of the
# mirrored state (-phi, -phi_dot) on the RIGHT.

int8 LEFT = 1
int8 RIGHT = -1

# stamp = the nominal impact time
std_msgs/Header header
# LEFT (phi = +amplitude) or RIGHT (phi = -amplitude)
int8 side
# nominal amplitude [rad]
float64 amplitude
# measured minus nominal pendulum angle, mirrored [rad]
float64 delta_phi
# measured minus nominal pendulum angular velocity, mirrored [rad/s]
float64 delta_phi_dot
# index of the nominal impact in the commander's schedule
uint32 impact_index
# time between the two samples the deviation was interpolated from [s]
float64 sample_gap
