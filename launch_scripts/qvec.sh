#!/usr/bin/env bash
# `launch_scripts/qvec.sh COMMAND ARGS...`: the one-time set-up (setup.sh), a build of the node
# binaries and the `qvec` launcher, then `qvec COMMAND ARGS...`. train.sh, eval.sh and
# reproduce.sh are this with their command.
#
# The build says what it compiles (cargo's "Compiling ..." lines) and, the first time, that it
# is the first build and about how long it takes; when nothing needs building it says nothing.
#
# QVEC_PROFILE picks the cargo profile (default release; the test suite gives `dev`, so that it
# runs the binaries it has already built instead of a second, release build of everything).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
profile="${QVEC_PROFILE:-release}"
case "$profile" in
  release) dir=release ;;
  dev) dir=debug ;;
  *[!a-zA-Z0-9_-]* | '') echo "qvec.sh: QVEC_PROFILE=$profile is not a cargo profile name (expected release, dev or one of Cargo.toml's)" >&2; exit 2 ;;
  *) dir="$profile" ;;
esac
"$root/launch_scripts/setup.sh"
if [[ ! -x "$root/target/$dir/qvec" ]]; then
  echo "qvec.sh: first build of the nodes and the qvec launcher ($profile, about 400 crates: 20-30 minutes on 2 cores, once; later only what changed)" >&2
fi
set +e
(cd "$root" && cargo build --profile "$profile" --color never --workspace --bins 2>&1) |
  grep --line-buffered -vE '^ *(Finished|Fresh) ' >&2
status=${PIPESTATUS[0]}
set -e
if [[ $status -ne 0 ]]; then
  echo "qvec.sh: the build failed (cargo build --profile $profile, exit $status); see above" >&2
  exit "$status"
fi
# The Python package (docs/python.md) is part of the set-up; the runs do not need it, so a
# machine without Python's venv still trains.
QVEC_PROFILE="$profile" "$root/launch_scripts/setup_python.sh" >/dev/null ||
  echo "qvec.sh: the Python package qvec_arms was not set up (launch_scripts/setup_python.sh, above); the runs do not need it" >&2
exec "$root/target/$dir/qvec" "$@"
