#!/usr/bin/env bash
# `launch_scripts/qvec.sh COMMAND ARGS...`: the one-time set-up (setup.sh), a build of the node
# binaries and the `qvec` launcher (quiet when up to date), then `qvec COMMAND ARGS...`.
# train.sh, eval.sh and reproduce.sh are this with their command.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/launch_scripts/setup.sh"
(cd "$root" && cargo build --release --quiet -p qvec-nodes -p qvec-sim-bridge -p qvec-tools --bins)
exec "$root/target/release/qvec" "$@"
