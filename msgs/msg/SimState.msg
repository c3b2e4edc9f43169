# The simulator's state s_t at control step `step` of `episode`, with the result of the step that
# led to it. Step 0 follows a reset: no action was applied, rewards are empty.

std_msgs/Header header
string run_id
uint64 episode
uint64 step

# The arms' joints (for matrix games: the state vector as positions, named after the state).
sensor_msgs/JointState joint_state
# s_t exactly as the agents' networks take it.
float32[] observation

# The joint action applied at step-1: one action index per agent, and its row-major joint index.
uint32[] applied_actions
uint64 applied_joint_index

# r^i_t, one per agent, and each agent's reward terms (row-major [n_agents, n_terms], summing to
# rewards[i]), in the order of reward_term_names.
float32[] rewards
string[] reward_term_names
float32[] reward_terms

# done = terminal or truncated. terminal: a real end of the task (no bootstrapping);
# truncated: the horizon was reached (the learner still bootstraps from observation).
bool done
bool terminal
bool truncated

# Scalar diagnostics of the state (pot height, tilt, ...).
string[] diagnostic_names
float64[] diagnostics
