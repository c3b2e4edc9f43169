#!/usr/bin/env bash
# Usage: discovery.sh [RANGE] [CALLER]
# Print the discovery range a run's nodes get, lower case: the one given ($1, from a script's
# --discovery; CALLER names that script in errors), else ROS 2's variables by rcl's rules (ROS_LOCALHOST_ONLY=1 wins, then
# ROS_AUTOMATIC_DISCOVERY_RANGE), else our default, localhost. The scripts pass the result to
# every node with --discovery, so all nodes of a run agree and the run's settings record it; the
# nodes apply the same rules when started by hand (nodes/src/discovery.rs) and refuse bad values.
set -euo pipefail
given="${1:-}"
if [[ -n "$given" ]]; then r="$given"
elif [[ "${ROS_LOCALHOST_ONLY:-}" == 1 ]]; then r=localhost
elif [[ -n "${ROS_AUTOMATIC_DISCOVERY_RANGE:-}" ]]; then r="$ROS_AUTOMATIC_DISCOVERY_RANGE"
else r=localhost; fi
r="$(tr '[:upper:]-' '[:lower:]_' <<< "$r")"
case "$r" in
  localhost|subnet|off|system_default) echo "$r" ;;
  *)
    src="--discovery"; [[ -z "$given" ]] && src="ROS_AUTOMATIC_DISCOVERY_RANGE"
    echo "${2:-discovery.sh}: $src ${given:-${ROS_AUTOMATIC_DISCOVERY_RANGE:-}}: expected localhost, subnet, off or system_default" >&2
    exit 2 ;;
esac
