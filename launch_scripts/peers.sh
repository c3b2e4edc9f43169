#!/usr/bin/env bash
# The MARL peers on our scene (docs/peers.md): BenchMARL's IQL, VDN and QMIX trained on the two-arm
# case 1 and case 2 scenes, evaluated greedily into our MCAP layout and classified by our behaviour
# classes (launch_scripts/peers.py; `--help` lists its options). Installs the project's Python
# environment with PyTorch and BenchMARL first (launch_scripts/setup_python.sh --peers, 4 GB once).
# Resumes: runs whose results are in docs/peers/runs with the same settings are not run again.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
py="$("$root/launch_scripts/setup_python.sh" --peers)"
exec "$py" "$root/launch_scripts/peers.py" "$@"
