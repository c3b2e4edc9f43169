# Run and episode control, published by the sim (or by a supervisor: STOP).
# START announces the run and the environment to the agents (repeated until every agent is
# ready); RESET announces the start of an episode; STOP ends the run.

uint8 START = 0
uint8 RESET = 1
uint8 STOP = 2

std_msgs/Header header
string run_id
uint8 command
# START: the first episode of this run; RESET: the episode starting; STOP: the last episode completed.
uint64 episode
# Episodes this run will play in total (the last is episodes - 1).
uint64 episodes
# STOP: why (e.g. "finished", "interrupted", "agent 1 timed out").
string reason

# The environment (START; repeated in RESET): name, k_i per agent, state dimension, horizon, and
# the whole qvec_core::env::EnvSpec as JSON.
string env_name
uint32[] action_sizes
uint32 state_dim
uint64 horizon
string spec_json
