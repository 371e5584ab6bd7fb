# What the commander is doing.

std_msgs/Header header
# idle, aligning, juggling, swing_up
string mode
# nearest, interpolated or online
string feedback
# amplitude the tables are selected for now [deg]
float64 active_amplitude_deg
# amplitude the commander steps towards [deg]
float64 target_amplitude_deg
# nominal impacts since juggling started
uint32 impact_count
# transitions that fell back to the nominal motion (late or failed table answer)
uint32 fallbacks
# the last reason for a fallback, empty if none
string last_fallback_reason
