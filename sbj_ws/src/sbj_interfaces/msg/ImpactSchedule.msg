# The commander's next nominal impact.

int8 LEFT = 1
int8 RIGHT = -1

# stamp = publication time
std_msgs/Header header
# absolute time of the nominal impact
builtin_interfaces/Time impact_time
# LEFT (phi = +amplitude) or RIGHT (phi = -amplitude)
int8 side
# nominal amplitude at this impact [rad]
float64 amplitude
# running index of the impact since the commander started juggling
uint32 impact_index
