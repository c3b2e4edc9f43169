#!/usr/bin/env bash
# Usage: launch_scripts/starts.sh [--starts N] [--domain D] [--keystore DIR] [--out DIR]
#
# Back-to-back starts of short runs on one domain, beside a second run that loads the machine:
# N times (default 200) `qvec train --mock table1 --episodes 2` on domain D (default 210), each
# started as soon as the one before has ended, so that every run meets the departing
# participants of the one before; meanwhile a long mock run trains on domain D+1. A start
# counts when the run ends with both episodes played; a failed one is listed with the line that
# says why. With --keystore every run is secured from that keystore. Prints one summary line
# and exits 1 if any start failed. Not in the test suite: 200 starts take about 15 minutes
# (secured: about 33, measured beside the load run at load 3-6).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
starts=200 domain=210 keystore="" out=""
usage() { sed -n '/^# Usage:/,/^set /p' "$0" | sed '$d; s/^# \{0,1\}//' >&2; exit 2; }
while [[ $# -gt 0 ]]; do
  case "$1" in
    --starts) starts="$2"; shift 2 ;;
    --domain) domain="$2"; shift 2 ;;
    --keystore) keystore="$2"; shift 2 ;;
    --out) out="$2"; shift 2 ;;
    -h|--help) usage ;;
    *) echo "starts.sh: unknown argument $1" >&2; usage ;;
  esac
done
[[ "$starts" =~ ^[1-9][0-9]*$ ]] || { echo "starts.sh: --starts $starts: expected a whole number >= 1" >&2; exit 2; }
[[ "$domain" =~ ^[0-9]+$ && $domain -le 231 ]] || { echo "starts.sh: --domain $domain: expected 0-231 (the load runs on D+1)" >&2; exit 2; }
out="${out:-$(mktemp -d -t qvec-starts-XXXXXX)}"
mkdir -p "$out"
profile="${QVEC_PROFILE:-release}"
bin="$root/target/$([[ $profile == dev ]] && echo debug || echo "$profile")"
"$root/launch_scripts/setup.sh"
(cd "$root" && cargo build --quiet --profile "$profile" --workspace --bins)
secure=()
[[ -z $keystore ]] || secure=(--keystore "$keystore")
train() { "$bin/qvec" train --mock table1 --quiet --no-record --runs-dir "$out/runs" --bags-dir "$out/bags" "${secure[@]}" "$@"; }

# Not through train(): a function in the background is a subshell, and $! would be its pid, not
# the launcher's, which the trap must stop.
"$bin/qvec" train --mock table1 --quiet --no-record --runs-dir "$out/runs" --bags-dir "$out/bags" "${secure[@]}" \
  --episodes 1000000 --domain-id $((domain + 1)) --name load >"$out/load.log" 2>&1 &
load=$!
trap 'kill -TERM $load 2>/dev/null; wait $load 2>/dev/null || true' EXIT
echo "starts.sh: $starts starts on domain $domain beside a load run on domain $((domain + 1)), in $out" >&2
ok=0 failed=()
for i in $(seq 1 "$starts"); do
  rm -rf "$out/runs/s$i"
  if train --episodes 2 --domain-id "$domain" --name "s$i" >"$out/s$i.log" 2>&1 && [[ $(wc -l <"$out/runs/s$i/returns.csv") -eq 3 ]]; then
    ok=$((ok + 1))
  else
    failed+=("s$i")
    echo "starts.sh: start $i failed: $(grep -m1 'failed' "$out/s$i.log" || tail -n 1 "$out/s$i.log")" >&2
  fi
  (( i % 20 == 0 )) && echo "starts.sh: $ok of $i started (load $(cut -d' ' -f1-3 /proc/loadavg))" >&2
done
echo "starts.sh: $ok of $starts runs started and finished${failed:+; failed: ${failed[*]}}"
[[ ${#failed[@]} -eq 0 ]]
