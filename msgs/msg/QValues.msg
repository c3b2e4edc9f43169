# One agent's Q-values Q^i_phi(s, .) over the joint action space, exchanged so that every agent
# can compute a* = P{Q}. kind ACTING: one state s_t (batch_size 1) for choosing a_t at
# (episode, step). kind TRAINING: the next states of a replay batch for update `round`.

uint8 KIND_ACTING = 0
uint8 KIND_TRAINING = 1

std_msgs/Header header
string run_id
uint32 agent_id
uint64 episode
uint64 step
# ACTING: 0. TRAINING: the update number (the same in every agent).
uint64 round
uint8 kind

# A digest of the batch's sample indices (0 for ACTING): every agent must have drawn the same batch.
uint64 batch_digest
uint32 batch_size
# This message holds rows [row_offset, row_offset + rows) of the batch (rows = 0: all of it).
# TRAINING values are split into messages of about 1 KB: large samples stall the DDS stream.
uint32 row_offset
uint32 rows
# m = prod k_i, the size of the joint action space.
uint32 n_joint
# Row-major [batch_size, n_joint]; finite.
float32[] values
