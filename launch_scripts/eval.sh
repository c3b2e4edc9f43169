#!/usr/bin/env bash
# Greedy evaluation of a trained run from its checkpoints (`qvec eval`): the same sim and agent
# processes, no exploration, no learning; writes runs/NAME/eval/ and, for MuJoCo runs, the
# behaviour class (runs/NAME/eval/behaviour.json). `launch_scripts/eval.sh --help` for options.
exec "$(dirname "${BASH_SOURCE[0]}")/qvec.sh" eval "$@"
