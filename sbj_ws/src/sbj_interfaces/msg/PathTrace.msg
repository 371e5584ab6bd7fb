# One node's passage of the critical path for one nominal impact: impact -> deviation ->
# request -> table answer -> plan -> plant. Every node on the path publishes one record an
# impact on /sbj/trace (always on; the bag keeps it); sbj_analysis joins the records of an
# impact and reports the time of each hop.

# deviation node: the measurement time (header stamp) of the sample that closed the impact
string SAMPLE_MEASURED = "sample_measured"
# deviation node: when that sample arrived, and when the deviation went to publish() (a
# subscriber may have it before publish() returns)
string SAMPLE_RECEIVED = "sample_received"
string DEVIATION_PUBLISHED = "deviation_published"
# commander: the deviation's arrival, the request going to the client
string DEVIATION_RECEIVED = "deviation_received"
string REQUEST_SENT = "request_sent"
# table server: the request's arrival, and the answer ready to be sent (rclpy sends it next)
string REQUEST_RECEIVED = "request_received"
string ANSWER_READY = "answer_ready"
# commander: the answer's arrival, a fallback decided, the plan going to publish()
string ANSWER_RECEIVED = "answer_received"
string FALLBACK = "fallback"
string PLAN_PUBLISHED = "plan_published"
# sim_node or driver_node: the trajectory's arrival, and its hand-over to the paddle axis
string PLAN_RECEIVED = "plan_received"
string PLAN_QUEUED = "plan_queued"

# stamp = the nominal impact the record belongs to; zero in the plant's records (the plant knows
# only the trajectory), which are joined to the commander's through plan_start
std_msgs/Header header
# start of the paddle trajectory that follows the impact (the JointTrajectory's header stamp);
# zero where the node does not know it
builtin_interfaces/Time plan_start
# the node that wrote the record (deviation, commander, tables, sim, driver)
string node
# the hops in the order they happened, and the time of each (ROS time of that node's clock)
string[] hops
builtin_interfaces/Time[] times
