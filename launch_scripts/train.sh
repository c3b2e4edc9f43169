#!/usr/bin/env bash
# Train the two arms as independent agents over DDS (or a matrix game: --mock GAME): one sim
# process, one agent process per arm and a recorder, supervised by `qvec train`
# (nodes/tools/src/run.rs). Everything of the run goes to runs/NAME/ (run.toml, CSVs,
# checkpoints, logs) and bags/NAME.mcap; Ctrl-C stops the nodes cleanly and --resume continues.
# `launch_scripts/train.sh --help` lists the options.
exec "$(dirname "${BASH_SOURCE[0]}")/qvec.sh" train "$@"
