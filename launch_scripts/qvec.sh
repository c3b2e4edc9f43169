#!/usr/bin/env bash
# `launch_scripts/qvec.sh COMMAND ARGS...`: the one-time set-up (setup.sh), a build of the node
# binaries and the `qvec` launcher, then `qvec COMMAND ARGS...`. train.sh, eval.sh and
# reproduce.sh are this with their command.
#
# The build says what it compiles (cargo's "Compiling ..." lines) and, the first time, that it
# is the first build and about how long it takes; when nothing needs building it says nothing.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/launch_scripts/setup.sh"
if [[ ! -x "$root/target/release/qvec" ]]; then
  echo "qvec.sh: first build of the nodes and the qvec launcher (release, about 400 crates: 20-30 minutes on 2 cores, once; later only what changed)" >&2
fi
set +e
(cd "$root" && cargo build --release --color never -p qvec-nodes -p qvec-sim-bridge -p qvec-tools --bins 2>&1) |
  grep --line-buffered -vE '^ *(Finished|Fresh) ' >&2
status=${PIPESTATUS[0]}
set -e
if [[ $status -ne 0 ]]; then
  echo "qvec.sh: the build failed (cargo build --release, exit $status); see above" >&2
  exit "$status"
fi
exec "$root/target/release/qvec" "$@"
