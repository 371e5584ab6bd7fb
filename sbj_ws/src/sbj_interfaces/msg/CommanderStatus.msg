# What the commander is doing.

std_msgs/Header header
# waiting (for a peak), swing_up, approach, juggling, state_lost
string mode
# nearest, interpolated or online
string feedback
# amplitude the tables are selected for now [deg]
float64 active_amplitude_deg
# amplitude the commander steps towards [deg]
float64 target_amplitude_deg
# nominal impacts since juggling started
uint32 impact_count
# transitions that fell back to the nominal motion (late, failed or unfit table answer,
# no deviation)
uint32 fallbacks
# the last reason for a fallback, empty if none
string last_fallback_reason
# transitions answered by the table server
uint32 table_answers
# transitions answered by the online solve (feedback online)
uint32 online_answers
# online solves that missed their deadline, so that the table was asked instead
uint32 online_misses
