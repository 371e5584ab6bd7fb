# The simulator's ground truth of the ball, in the world frame (x right, y up, pivot at origin).

uint8 FLIGHT = 0
uint8 CONTACT = 1
uint8 DROPPED = 2

std_msgs/Header header
# centre of the ball [m]; z = 0
geometry_msgs/Point position
# [m/s]
geometry_msgs/Vector3 velocity
# FLIGHT, CONTACT or DROPPED
uint8 phase
# number of paddle impacts since the ball was (re)launched
uint32 impacts
