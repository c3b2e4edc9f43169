#!/usr/bin/env bash
# Usage: launch_scripts/strangers.sh [--runs N] [--alone K] [--every M] [--episodes E] [--domain D] [--out DIR] [--stream-control P]
#
# A secured run beside strangers on its domain, N times (default 50), each time beside another
# mix of them, after K runs alone (default 3) that give the reference (bitwise) and the spread of
# steps/s. Every run is `qvec train --mock table1 --keystore` (E episodes, default 300) on domain
# D (default 200). The strangers, in a mix that rotates with the run's index i:
#   - 1 to 3 Cyclone DDS participants (Debian's libddsc, DDS Security on) of another CA: the
#     observer enclave of a second, independent keystore (tests/cyclone/secure_peer);
#   - a RustDDS participant of another CA (tests/bin/rogue_peer with that enclave), every run;
#   - a participant of our CA whose permissions grant other topics (/other instead of /qvec), so
#     it authenticates but may read and write nothing of the run (every other run);
#   - a stream of handshake requests: one process that makes a new RustDDS participant of
#     another CA every 0.3 s, each living 1 s (each new GUID sends its requests to every node
#     and is refused by each), every third run.
# A run passes if it finishes, its joint actions (joints.csv), returns (returns.csv without the
# wall time) and the agents' final checkpoints equal the reference byte for byte, and its
# steps/s lies within the spread of the runs alone around it (min-max, widened by 10 %: the
# strangers cost the nodes a little CPU). The runs alone: K before the first run beside
# strangers, then one after every M (default 5), since this machine's speed drifts within the
# hour; a block of M runs is judged against the two runs alone that enclose it, and its lines
# are printed then. A summary (with how many runs were below and above their band) and exit
# status 1 if any run failed.
# The strangers run under SCHED_IDLE (chrt --idle), standing in for processes on other hosts:
# their traffic reaches the run's nodes, their own CPU comes out of the run's as little as one
# host allows (a node that wakes preempts them at once; nice 19 does not promise that). The
# stream is one process rather than a process started every 0.3 s: that cost the 2-core host
# 0.77 of a core in process starts and slowed the run to 65 % of its speed alone, while the
# run's own CPU grew 11 % (docs/security.md).
# --stream-control P: instead of the loop, P pairs of runs beside one Cyclone and one RustDDS
# stranger and the handshake stream, the stream on the run's domain in one run of a pair and on
# another domain (D + 1: its CPU on this host, none of its traffic) in the other; it prints the
# steps/s and the CPU seconds of each run (the launcher and its nodes), so that what the stream's traffic costs the
# nodes is told apart from what its CPU costs this host.
# Not in the test suite: 50 runs and 13 alone take about 30 minutes on 2 cores.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
runs=50 alone=3 every=5 episodes=300 domain=200 out="" control=0
usage() { sed -n '/^# Usage:/,/^set /p' "$0" | sed '$d; s/^# \{0,1\}//' >&2; exit 2; }
while [[ $# -gt 0 ]]; do
  case "$1" in
    --runs) runs="$2"; shift 2 ;;
    --alone) alone="$2"; shift 2 ;;
    --every) every="$2"; shift 2 ;;
    --episodes) episodes="$2"; shift 2 ;;
    --domain) domain="$2"; shift 2 ;;
    --out) out="$2"; shift 2 ;;
    --stream-control) control="$2"; shift 2 ;;
    -h|--help) usage ;;
    *) echo "strangers.sh: unknown argument $1" >&2; usage ;;
  esac
done
for v in runs alone every episodes domain control; do
  [[ "${!v}" =~ ^[0-9]+$ ]] || { echo "strangers.sh: --$v ${!v}: expected a whole number" >&2; exit 2; }
done
[[ $alone -ge 1 ]] || { echo "strangers.sh: --alone $alone: the reference needs at least 1 run alone" >&2; exit 2; }
[[ $every -ge 1 ]] || { echo "strangers.sh: --every $every: expected at least 1 (a run alone after every M runs beside strangers)" >&2; exit 2; }
[[ $domain -le 230 ]] || { echo "strangers.sh: --domain $domain: expected 0-230 (the keystore's domains)" >&2; exit 2; }
out="${out:-$(mktemp -d -t qvec-strangers-XXXXXX)}"
mkdir -p "$out"
profile="${QVEC_PROFILE:-release}"
bin="$root/target/$([[ $profile == dev ]] && echo debug || echo "$profile")"
if (( control > 0 )); then
  echo "strangers.sh: $control pairs of runs beside the handshake stream on domain $domain and on $((domain + 1)), table1 x $episodes episodes, in $out" >&2
else
  echo "strangers.sh: $runs runs beside strangers after $alone alone, table1 x $episodes episodes, domain $domain, in $out" >&2
fi
"$root/launch_scripts/setup.sh"
(cd "$root" && cargo build --quiet --profile "$profile" --workspace --bins)
peer="$("$root/tests/cyclone/build.sh" "$out/cyclone")"

# Our keystore, another CA's, and an enclave of ours with permissions for other topics.
[[ -d "$out/ks" ]] || "$root/launch_scripts/keystore.sh" "$out/ks" >/dev/null
[[ -d "$out/other" ]] || "$root/launch_scripts/keystore.sh" "$out/other" >/dev/null
narrow="$out/narrow"
rm -rf "$narrow" && cp -r "$out/ks/enclaves/qvec/observer" "$narrow"
sed -i 's#rt/qvec/#rt/other/#g' "$narrow/permissions.xml"
openssl smime -sign -text -in "$narrow/permissions.xml" -out "$narrow/permissions.p7s" \
  -signer "$out/ks/public/permissions_ca.cert.pem" -inkey "$out/ks/private/permissions_ca.key.pem"

pids=()
stop_strangers() {
  for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null || true; done
  for p in "${pids[@]}"; do wait "$p" 2>/dev/null || true; done
  pids=()
}
trap stop_strangers EXIT
rogue() { # name enclave-dir seconds (exec: run in the background, its pid is the peer's)
  exec chrt --idle 0 "$bin/rogue_peer" --domain-id "$domain" --run-id stranger --seconds "$3" --keystore "$(dirname "$(dirname "$(dirname "$2")")")" \
    --enclave "/qvec/$(basename "$2")" --node-name observer >>"$out/$1.log" 2>&1
}
cyclone() { # number: a Cyclone DDS participant of another CA, in the background, its pid in pids
  chrt --idle 0 "$peer" --domain-id "$domain" --run-id stranger --seconds 3600 --want 100000000 \
    --enclave "$out/other/enclaves/qvec/observer" >>"$out/cyclone$1.log" 2>&1 </dev/null &
  pids+=($!)
}
stream() { # domain: the handshake stream of another CA there, in the background, its pid in pids
  chrt --idle 0 "$bin/rogue_peer" --domain-id "$1" --run-id stranger --seconds 3600 --keystore "$out/other" \
    --enclave /qvec/observer --node-name observer --stream-every-ms 300 >>"$out/handshake-stream.log" 2>&1 </dev/null &
  pids+=($!)
}
start_strangers() { # run index; sets pids and mix (not to be called in a subshell)
  local i=$1 n=$(( i % 3 + 1 ))
  for c in $(seq 1 $n); do cyclone "$c"; done
  mix="cyclone-other-ca x$n"
  rogue rustdds-other-ca "$out/other/enclaves/qvec/observer" 3600 </dev/null &
  pids+=($!); mix="$mix, rustdds-other-ca"
  if (( i % 2 == 0 )); then
    # Our CA's identity (the observer's certificate), permissions for other topics.
    local ks="$out/narrow-ks"
    rm -rf "$ks" && mkdir -p "$ks/enclaves/qvec" && cp -r "$narrow" "$ks/enclaves/qvec/observer"
    rogue narrow-permissions "$ks/enclaves/qvec/observer" 3600 </dev/null &
    pids+=($!); mix="$mix, our-ca-other-topics"
  fi
  if (( i % 3 == 0 )); then
    stream "$domain"; mix="$mix, handshake-stream"
  fi
}

one_run() { # name [wrapper command...] -> "steps/s" or a failure line
  local name=$1 dir="$out/runs/$1"
  shift
  rm -rf "$dir"
  if ! "$@" "$bin/qvec" train --mock table1 --episodes "$episodes" --keystore "$out/ks" --domain-id "$domain" \
      --name "$name" --quiet --runs-dir "$out/runs" --bags-dir "$out/bags" >"$out/$name.train.log" 2>&1; then
    echo "FAILED: $(tail -n 2 "$out/$name.train.log" | head -n 1)"
    return
  fi
  python3 -c 'import json,sys; print("%.1f" % json.load(open(sys.argv[1]))["steps_per_s"])' "$dir/sim_report.json"
}
same_as_reference() { # name -> "" or what differs
  local d="$out/runs/$1" r="$out/runs/alone-1" diff=""
  cmp -s "$d/joints.csv" "$r/joints.csv" || diff="$diff joints.csv"
  cmp -s <(cut -d, -f1-5 "$d/returns.csv") <(cut -d, -f1-5 "$r/returns.csv") || diff="$diff returns.csv"
  for a in 0 1; do
    local f="checkpoints/agent$a-ep$(printf %06d "$episodes").ckpt"
    cmp -s "$d/$f" "$r/$f" || diff="$diff $f"
  done
  echo "$diff"
}

if (( control > 0 )); then
  for k in $(seq 1 "$control"); do
    for where in same other; do
      cyclone 1
      rogue rustdds-other-ca "$out/other/enclaves/qvec/observer" 3600 </dev/null &
      pids+=($!)
      if [[ $where == same ]]; then stream "$domain"; else stream $((domain + 1)); fi
      sleep 1
      name="control-$where-$k"
      r=$(one_run "$name" /usr/bin/time -f "%U %S" -o "$out/$name.cpu")
      stop_strangers
      cpu=$(awk '{printf "%.2f", $1 + $2}' "$out/$name.cpu")
      echo "$name [stream on $( [[ $where == same ]] && echo "the run's domain" || echo "domain $((domain + 1))" )]: $r steps/s, the run's CPU $cpu s (load $(cut -d' ' -f1 /proc/loadavg))"
    done
  done
  exit 0
fi

# This machine's speed drifts by a third within an hour (docs/security.md), so the reference
# speed is measured beside the runs, not once before them: K runs alone first, then one more
# after every EVERY runs beside strangers, and each run is judged against the runs alone just
# before and just after its block.
alone_speeds=()
alone_run() { # index -> appends its steps/s to alone_speeds, or ends the script
  local r d
  r=$(one_run "alone-$1")
  [[ $r == FAILED* ]] && { echo "strangers.sh: run alone-$1 $r" >&2; exit 1; }
  d=$(same_as_reference "alone-$1")
  [[ -z $d ]] || { echo "strangers.sh: run alone-$1 differs from alone-1 in$d: the runs alone are not deterministic" >&2; exit 1; }
  alone_speeds+=("$r")
  echo "alone-$1: $r steps/s (load $(cut -d' ' -f1 /proc/loadavg))" >&2
}
band() { # speeds... -> "low high": their min-max, widened by 10 %
  python3 -c 'import sys; v=[float(x) for x in sys.argv[1:]]; print("%.1f %.1f" % (min(v) * 0.9, max(v) * 1.1))' "$@"
}
for k in $(seq 1 "$alone"); do alone_run "$k"; done
echo "strangers.sh: alone ${alone_speeds[*]} steps/s; one run alone more after every $every runs beside strangers (load $(cut -d' ' -f1-3 /proc/loadavg))" >&2

passed=0 failed=0 slower=0 faster=0 block=() na=$alone
judge() { # the block's runs against the runs alone before and after it
  local low high
  read -r low high < <(band "${alone_speeds[@]: -2}")
  for line in "${block[@]}"; do
    local i mixed r load diff why=()
    IFS=$'\t' read -r i mixed r load diff <<<"$line"
    [[ -n $diff ]] && why+=("$diff")
    if [[ $r != FAILED* ]]; then
      if python3 -c "import sys; sys.exit(0 if $r < $low else 1)"; then why+=("steps/s below $low-$high"); slower=$((slower + 1)); fi
      if python3 -c "import sys; sys.exit(0 if $r > $high else 1)"; then why+=("steps/s above $low-$high"); faster=$((faster + 1)); fi
    fi
    local verdict=ok
    if [[ ${#why[@]} -eq 0 ]]; then passed=$((passed + 1)); else failed=$((failed + 1)); verdict="FAILED: $(IFS=';'; echo "${why[*]}")"; fi
    echo "with-$i [$mixed]: ${r} steps/s: $verdict (band $low-$high from the runs alone around it; load $load)"
  done
  block=()
}
for i in $(seq 1 "$runs"); do
  start_strangers "$i"
  sleep 1 # the strangers are up and announcing before the run's nodes start
  r=$(one_run "with-$i")
  stop_strangers
  diff=""
  if [[ $r == FAILED* ]]; then
    diff="did not finish"
  else
    d=$(same_as_reference "with-$i")
    [[ -z $d ]] || diff="differs from the run alone in$d"
  fi
  block+=("$(printf '%s\t%s\t%s\t%s\t%s' "$i" "$mix" "$r" "$(cut -d' ' -f1 /proc/loadavg)" "$diff")")
  if (( i % every == 0 || i == runs )); then
    na=$((na + 1)); alone_run "$na"; judge
  fi
done
echo "strangers.sh: $passed passed, $failed failed (of $runs runs beside strangers; $slower below the band, $faster above it; alone ${alone_speeds[*]} steps/s)"
[[ $failed -eq 0 ]]
