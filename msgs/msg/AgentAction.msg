# One agent's component of the joint action for one control step of the lock-step protocol.
# Each agent publishes only its own component; the sim applies the joint action once it holds
# every agent's component for (run_id, episode, step).

std_msgs/Header header
string run_id
uint32 agent_id
uint64 episode
uint64 step

# This agent's action: an index into its k_i discrete actions, and its label (e.g. "(-0.1, 0)").
uint32 action
string action_label

# The whole joint action a_t this agent computed from every agent's Q-values (row-major joint
# index, agent 0 most significant, and its components). Every agent computes the same one; the
# sim checks they agree. An independent learner (no Q exchange) computes none: joint_actions is
# empty and joint_index 0, and the sim checks only the agents that sent one.
uint64 joint_index
uint32[] joint_actions

# Selection details: whether the epsilon-greedy draw explored, the epsilon in force, and the
# kind of solution the operator found (e.g. "pure_nash", "fallback").
bool explored
float64 epsilon
string outcome

# NashConv of the choice on the exchanged Q-values of this state: the sum over agents of what each
# could gain by deviating alone from the chosen joint action (or, for a distribution operator,
# from the chosen distribution), 0 for an equilibrium. NaN for an independent learner (no Q
# exchange). Bags recorded before this field decode with NaN here.
float64 nash_conv
