#!/usr/bin/env bash
# Greedy evaluation of a trained run: the same sim and agent processes as training, with the
# agents resumed from their checkpoints in --eval mode (no exploration, no learning). Reports the
# returns per episode and the behaviour: which joint actions were played, i.e. which arms lifted.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

usage() {
  cat <<'EOF'
Usage: launch_scripts/eval.sh --name NAME [options]

  --name NAME          the training run in runs/NAME (made by train.sh)
  --checkpoint WHICH   last (default: the exit checkpoint) or an episode number (agent<i>-ep<N>)
  --episodes N         greedy episodes to play (default 5)
  --domain-id N        DDS domain (default $ROS_DOMAIN_ID, else 0)
  --discovery RANGE    localhost (default) | subnet | off, as for train.sh
  --bag FILE           also record the evaluation episodes to FILE (.mcap)
  -h, --help           this help

Writes runs/NAME/eval/ (returns.csv, joints.csv, logs/) and prints the mean returns and, per
agent, how often it took each action (for the paper's tables: 0 = stay, 1 = elevate). MuJoCo
runs: instead, the behaviour class of `qvec classify` (qvec_scene::behaviour) as one JSON
line, also saved to runs/NAME/eval/behaviour.json.
EOF
}

name="" which="last" episodes=5 domain="${ROS_DOMAIN_ID:-0}" bag="" discovery_opt=""
while [[ $# -gt 0 ]]; do
  case "$1" in
    --name) name="$2"; shift 2 ;;
    --checkpoint) which="$2"; shift 2 ;;
    --episodes) episodes="$2"; shift 2 ;;
    --domain-id) domain="$2"; shift 2 ;;
    --discovery) discovery_opt="$2"; shift 2 ;;
    --bag) bag="$2"; shift 2 ;;
    -h|--help) usage; exit 0 ;;
    *) echo "eval.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
done
[[ -n "$name" ]] || { echo "eval.sh: --name is required (see --help)" >&2; exit 2; }
run_dir="$root/runs/$name"
[[ -f "$run_dir/settings.env" ]] || { echo "eval.sh: $run_dir/settings.env not found; train with launch_scripts/train.sh first" >&2; exit 2; }
# shellcheck disable=SC1091
source "$run_dir/settings.env"
# The evaluation is a run of its own: its discovery range is this call's, not the training's.
discovery="$("$root/launch_scripts/discovery.sh" "$discovery_opt" eval.sh)" || exit 2

ckpts=()
for ((i = 0; i < agents; i++)); do
  if [[ "$which" == last ]]; then f="$run_dir/checkpoints/agent$i-last.ckpt"
  else f="$run_dir/checkpoints/agent$i-ep$(printf %06d "$which").ckpt"; fi
  [[ -f "$f" ]] || { echo "eval.sh: checkpoint $f not found" >&2; exit 2; }
  ckpts+=("$f")
done

# Until the nodes run, a signal just ends the script (after the current build step).
trap 'echo "eval.sh: interrupted before the run started" >&2; exit 130' INT TERM
"$root/launch_scripts/setup.sh"
packages=(-p qvec-nodes)
[[ -z "$mock" ]] && packages+=(-p qvec-sim-bridge -p qvec-tools)
(cd "$root" && cargo build --release --quiet "${packages[@]}" --bins)
bin="$root/target/release"

out="$run_dir/eval"
rm -rf "$out"
mkdir -p "$out/logs"
common=(--domain-id "$domain" --discovery "$discovery" --run-id "$name-eval")
pids=()
on_signal() { for p in "${pids[@]+"${pids[@]}"}"; do kill -TERM "$p" 2>/dev/null || true; done; }
trap on_signal INT TERM

if [[ -n "$bag" ]]; then
  # The recorder first, so that it hears the evaluation from its START on; it stops by itself
  # after the sim's STOP.
  mkdir -p "$(dirname "$bag")"
  rec=("${common[@]}" --output "$bag" --config-file "$config" --operator "$operator" --seed "$seed"
    --meta "sim=${mock:-mujoco}" --meta "agents=$agents" --meta "eval_of=$name" --meta "checkpoint=$which")
  [[ -n "$costs" ]] && rec+=(--costs "$costs")
  for s in "${sets[@]+"${sets[@]}"}"; do rec+=(--set "$s"); done
  "$bin/recorder" "${rec[@]}" > "$out/logs/recorder.log" 2>&1 &
  pids+=("$!")
  wait_rec=(--wait-for-recorder) # the sim holds the run until the recorder is subscribed
fi

sim_args=("${common[@]}" "${wait_rec[@]+"${wait_rec[@]}"}" --episodes "$episodes" --progress-every 0 --csv "$out/returns.csv" --joint-log "$out/joints.csv")
if [[ -n "$mock" ]]; then
  if [[ -f "$mock" ]]; then sim_args+=(--game-file "$mock"); else sim_args+=(--game "$mock"); fi
  [[ -n "$costs" ]] && sim_args+=(--costs "$costs")
  [[ -n "$horizon" ]] && sim_args+=(--horizon "$horizon")
  "$bin/mock_sim" "${sim_args[@]}" > "$out/logs/sim.log" 2>&1 &
else
  [[ -x "$bin/sim_bridge_node" ]] || { echo "eval.sh: the MuJoCo DDS bridge is not built in this checkout yet" >&2; exit 2; }
  case "$costs" in
    "") ;;
    case1|case2) sim_args+=(--preset "$costs") ;;
    *) sim_args+=(--costs "$costs") ;;
  esac
  "$bin/sim_bridge_node" "${sim_args[@]}" --seed "$seed" > "$out/logs/sim.log" 2>&1 &
fi
pids+=("$!")
for ((i = 0; i < agents; i++)); do
  a=("${common[@]}" --agent-id "$i" --config "$config" --operator "$operator" --seed "$seed" --eval --resume "${ckpts[$i]}")
  for s in "${sets[@]+"${sets[@]}"}"; do a+=(--set "$s"); done
  "$bin/agent" "${a[@]}" > "$out/logs/agent$i.log" 2>&1 &
  pids+=("$!")
done
status=0
for p in "${pids[@]}"; do wait "$p" || status=1; done
trap - INT TERM
if [[ $status -ne 0 ]]; then
  echo "eval.sh: evaluation failed:" >&2
  grep -hE "^error" "$out"/logs/*.log >&2 || true
  exit 1
fi

echo "Greedy evaluation of $name ($which checkpoints, operator $operator, $episodes episodes)"
awk -F, -v n="$agents" 'NR == 1 {next} {
    e++; line = sprintf("  episode %d: returns", $1);
    for (i = 0; i < n; i++) { line = line sprintf(" %.2f", $(3 + i)); s[i] += $(3 + i) }
    t += $(3 + n); print line sprintf("  total %.2f", $(3 + n)) }
  END { line = "mean returns:"; for (i = 0; i < n; i++) line = line sprintf(" %.2f", s[i] / e);
        print line sprintf("  total %.2f", t / e) }' "$out/returns.csv"
if [[ -z "$mock" ]]; then
  # The behaviour class, in one place (qvec_scene::behaviour).
  if [[ -n "$bag" ]]; then cls=("$bag"); else cls=(--joint-log "$out/joints.csv"); fi
  "$bin/qvec" classify "${cls[@]}" | tee "$out/behaviour.json"
  exit 0
fi
echo "behaviour (share of steps per action):"
awk -F, -v n="$agents" -v tables="$( [[ "$mock" =~ ^table ]] && echo 1 || echo 0)" 'NR == 1 {next} {
    steps++; for (i = 0; i < n; i++) c[i, $(4 + i)]++; j[$3]++ }
  END {
    arm[0] = "left arm"; arm[1] = "right arm"; lab[0] = "stay"; lab[1] = "elevate";
    for (i = 0; i < n; i++) {
      line = sprintf("  agent %d%s:", i, (n == 2 ? " (" arm[i] ")" : ""));
      for (k = 0; k < 64; k++) if ((i, k) in c)
        line = line sprintf(" action %d%s %.0f%%", k, (tables && k in lab ? " (" lab[k] ")" : ""), 100 * c[i, k] / steps);
      print line }
    if (tables && n == 2) {
      lifted = "";
      if (c[0, 1] > steps / 2) lifted = lifted "left ";
      if (c[1, 1] > steps / 2) lifted = lifted "right ";
      print "  arms that lifted (elevate in most steps): " (lifted == "" ? "none" : lifted) }
  }' "$out/joints.csv"
