# A node's claim of its role on the graph, latched on /sbj/claims. Two nodes of one role
# (two commanders, or two plants mixing their pendulums on /sbj/joint_states) must not run
# together: the older claim keeps the role, the newer node refuses to run and names the
# other's process (sbj_ros.claims).

# the role, namespaced: "/sbj/plant" for the simulator and the driver, else the node's
# fully qualified name ("/sbj/commander")
string role
# the claiming node's fully qualified name
string node
# where it runs: host name and process id, and a token unique to the node object (two nodes
# in one process differ by it)
string host
int32 pid
string token
# wall clock at start-up: the older claim keeps the role (ties: host, pid, token)
builtin_interfaces/Time started
