#!/usr/bin/env bash
# Tail latency under packet loss: a mock run (sim + 2 agents, LOCALHOST discovery) inside a
# network namespace of its own whose loopback drops a share of UDP packets at random
# (nftables `numgen random`; this kernel has no `tc netem`). Prints the drop counter, the
# sim's summary and every step over 20 ms. DDS traffic never leaves the namespace, which is
# removed on exit.
#
#   launch_scripts/netns_loss.sh [PER_MILLE (2)] [EPISODES (1000)] [OUT (a temporary folder)]
#
# Needs root, `ip` (iproute2) and `nft` (nftables; launch_scripts/setup.sh installs both) and
# the release binaries (cargo build --release).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
per_mille=${1:-2}
episodes=${2:-1000}
out=${3:-$(mktemp -d -t qvec-loss-XXXXXX)}
bin=${QVEC_BIN_DIR:-$root/target/release}
[[ $per_mille =~ ^[0-9]+$ && $per_mille -le 1000 ]] || { echo "PER_MILLE=$per_mille; expected an integer 0..1000" >&2; exit 2; }
[[ $episodes =~ ^[0-9]+$ && $episodes -ge 1 ]] || { echo "EPISODES=$episodes; expected a positive integer" >&2; exit 2; }
for b in mock_sim agent; do [[ -x $bin/$b ]] || { echo "no $bin/$b; run cargo build --release first" >&2; exit 2; }; done
command -v nft >/dev/null || { echo "nft not found; install nftables (launch_scripts/setup.sh)" >&2; exit 2; }
[[ $(id -u) == 0 ]] || { echo "needs root (ip netns)" >&2; exit 2; }
mkdir -p "$out"
ns=qvec-loss-$$-$RANDOM
pids=()
cleanup() {
  for p in "${pids[@]}"; do kill -9 "$p" 2>/dev/null || true; done
  ip netns del "$ns" 2>/dev/null || true
}
trap cleanup EXIT
ip netns add "$ns"
ip -n "$ns" link set lo up
ip netns exec "$ns" nft add table inet qvec_loss
ip netns exec "$ns" nft add chain inet qvec_loss input '{ type filter hook input priority 0; }'
ip netns exec "$ns" nft add rule inet qvec_loss input meta l4proto udp numgen random mod 1000 '<' "$per_mille" counter drop
common=(--domain-id 7 --run-id netns-loss --peer-timeout-ms 10000)
ip netns exec "$ns" "$bin/mock_sim" --game table1 --episodes "$episodes" --progress-every 0 \
  --joint-log "$out/joints.csv" --step-latency-csv "$out/step_latency.csv" "${common[@]}" >"$out/sim.log" 2>&1 &
pids+=($!)
for i in 0 1; do
  ip netns exec "$ns" "$bin/agent" --agent-id $i --config "$root/nodes/config/mock.toml" \
    --latency-csv "$out/latency$i.csv" "${common[@]}" >"$out/agent$i.log" 2>&1 &
  pids+=($!)
done
rc=0
for p in "${pids[@]}"; do wait "$p" || rc=1; done
pids=()
echo "dropped: $(ip netns exec "$ns" nft list ruleset | grep -o 'packets [0-9]*' | head -1) (${per_mille} per mille of UDP)"
grep -h "summary:" "$out/sim.log" || { echo "no summary; logs in $out" >&2; rc=1; }
awk -F, 'NR > 1 { n++; if ($3 > 20000) { k++; s = s " " int($3 / 1000) } } END { print n " steps; " k + 0 " over 20 ms (ms):" s }' "$out/step_latency.csv"
echo "logs and CSVs in $out"
exit $rc
