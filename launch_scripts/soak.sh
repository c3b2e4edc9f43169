#!/usr/bin/env bash
# The soak (not part of the test suite; an hour or two on 2 cores): one long recorded MuJoCo
# training run (1000 episodes = 100,000 control steps) and one of the mock (100,000 episodes of
# table1 = 1,000,000 steps), each watched by `qvec soak`: every node's resident memory each
# minute, the sim's step times, and every state, action and acting Q-value accounted for in the
# bag. Writes docs/soak-mujoco.json, docs/soak-mock-table1.json and docs/soak.md; exit status 1
# if a target fails. Extra arguments go to both `qvec soak` calls (e.g. --rss-bound-mib 64).
#
#   launch_scripts/soak.sh              # both
#   SOAK=mujoco launch_scripts/soak.sh  # one (mujoco or mock)
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
status=0
if [[ "${SOAK:-mujoco}" == mujoco ]]; then
  "$root/launch_scripts/qvec.sh" soak --episodes 1000 --checkpoint-every 100 --domain-id 190 "$@" || status=1
fi
if [[ "${SOAK:-mock}" == mock ]]; then
  "$root/launch_scripts/qvec.sh" soak --mock table1 --episodes 100000 --checkpoint-every 1000 --domain-id 191 "$@" || status=1
fi
exit "$status"
