# Heartbeat and status of a node, published periodically and on every change of state.

uint8 STATE_STARTING = 0
uint8 STATE_WAITING = 1
uint8 STATE_READY = 2
uint8 STATE_RUNNING = 3
uint8 STATE_STOPPED = 4
uint8 STATE_ERROR = 5

std_msgs/Header header
string run_id
string node_name
# "agent", "sim", "mock_sim", "recorder", ...
string role
# -1 for nodes that are not agents.
int32 agent_id
uint8 state

# Progress.
uint64 episode
uint64 step
uint64 steps_total
uint64 updates

# Counters of messages ignored or rejected.
uint64 other_run_ignored
uint64 stale_ignored
uint64 duplicates_ignored
uint64 malformed_rejected

# Digest of the learning configuration: agents of one run must agree.
string config_digest
# Why the node stopped or failed (empty while running).
string reason
