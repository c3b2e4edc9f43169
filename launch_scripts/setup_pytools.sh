#!/usr/bin/env bash
# Python tools for checking bags and DDS traffic with software that knows nothing of this
# project: the PyPI packages `mcap` and `mcap-ros2-support` (bag readers), and with --cyclone
# also `cyclonedds` (Eclipse Cyclone DDS, its C library bundled: a DDS peer that is not RustDDS),
# installed into the git-ignored .deps/pytools/. Idempotent: a second call is a no-op (well
# under a second). Prints the folder to put on PYTHONPATH.
#   PYTHONPATH="$(launch_scripts/setup_pytools.sh)" python3 launch_scripts/check_bag.py bags/x.mcap
#   PYTHONPATH="$(launch_scripts/setup_pytools.sh --cyclone)" python3 launch_scripts/cyclone_peer.py --run-id R
#   PYTHONPATH="$(launch_scripts/setup_pytools.sh --tensorboard)" python3 launch_scripts/read_tensorboard.py runs/NAME/tensorboard
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
dest="$root/.deps/pytools"
stamp="$dest/.installed-mcap-1.3-ros2"
py="${PYTHON:-python3}"
mkdir -p "$dest"
# Tests run in parallel: one installer at a time.
exec 9> "$dest/.lock"
flock 9
if [[ ! -f "$stamp" ]]; then
  command -v "$py" >/dev/null || { echo "setup_pytools.sh: $py not found (needs Python 3.9+ and pip)" >&2; exit 2; }
  echo "setup_pytools.sh: installing mcap, mcap-ros2-support into $dest" >&2
  mkdir -p "$dest"
  "$py" -m pip install --quiet --disable-pip-version-check --upgrade --target "$dest" \
    "mcap>=1.1,<2" "mcap-ros2-support>=0.5,<1" >&2
  touch "$stamp"
fi
# --tensorboard: TensorBoard's own event reader (tensorboard.backend.event_processing), to read
# back the event files training writes.
if [[ "${1:-}" == --tensorboard && ! -f "$dest/.installed-tensorboard-2" ]]; then
  echo "setup_pytools.sh: installing tensorboard into $dest" >&2
  "$py" -m pip install --quiet --disable-pip-version-check --upgrade --target "$dest" "tensorboard>=2.14,<3" >&2
  touch "$dest/.installed-tensorboard-2"
fi
if [[ "${1:-}" == --cyclone && ! -f "$dest/.installed-cyclonedds-11.0.1" ]]; then
  echo "setup_pytools.sh: installing cyclonedds==11.0.1 into $dest" >&2
  "$py" -m pip install --quiet --disable-pip-version-check --upgrade --target "$dest" "cyclonedds==11.0.1" >&2
  touch "$dest/.installed-cyclonedds-11.0.1"
fi
echo "$dest"
