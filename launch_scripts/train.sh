#!/usr/bin/env bash
# Train the two arms as independent agents over DDS: one sim process (MuJoCo bridge, or the
# matrix-game mock with --mock) and one agent process per arm. Everything of the run goes to
# runs/<name>/. Ctrl-C stops exactly the processes this script started (agents write their exit
# checkpoints); --resume continues a stopped run from its newest common checkpoint.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

usage() {
  cat <<'EOF'
Usage: launch_scripts/train.sh [options]

Sim:
  --mock GAME          matrix-game mock sim instead of MuJoCo: table1 | table2 | table3 | pd |
                       pennies | path/to/game.toml
  --costs C1,C2        elevation costs (tables: override the preset's; MuJoCo: cost vector),
                       or a MuJoCo preset name: case1 (-5,-5) | case2 (0,-5)
  --horizon N          steps per episode (mock; default the game's)
Learning:
  --operator OP        max | nash | maximin (default nash)
  --seed N             run seed (default 0)
  --episodes N         episodes to train (default 300 mock, 1000 MuJoCo)
  --config FILE        hyper-parameters TOML (default nodes/config/mock.toml or arms.toml)
  --set KEY=VALUE      override one hyper-parameter (repeatable)
  --agents N           number of agents (default 2)
Run:
  --name NAME          run folder runs/NAME (default <game>-<operator>-s<seed>)
  --domain-id N        DDS domain (default $ROS_DOMAIN_ID, else 0)
  --discovery RANGE    localhost (default: all DDS traffic stays on loopback) | subnet (every
                       interface: runs across machines) | off; default from
                       $ROS_AUTOMATIC_DISCOVERY_RANGE, or localhost with $ROS_LOCALHOST_ONLY=1
  --checkpoint-every N checkpoint every N episodes (default 10)
  --peer-timeout-ms N  per-step wait for a peer before stopping (default 10000)
  --resume             continue runs/NAME from its newest checkpoint common to all agents
  --no-record          do not record the run to bags/<name>.mcap
  --quiet              no progress lines
  -h, --help           this help

Writes runs/<name>/: returns.csv (per-episode returns per agent and total), agent<i>.csv
(returns, epsilon, updates, loss), joints.csv (every applied joint action), logs/, checkpoints/,
config.toml (the effective hyper-parameters) and settings.env (for eval.sh).
Example: launch_scripts/train.sh --mock table1 --operator nash --episodes 300
EOF
}

mock="" costs="" horizon="" operator="nash" seed=0 episodes="" config="" name="" agents=2
domain="${ROS_DOMAIN_ID:-0}" discovery="" ckpt_every=10 peer_timeout=10000 resume=0 record=1 quiet=0
sets=()
while [[ $# -gt 0 ]]; do
  case "$1" in
    --mock) mock="$2"; shift 2 ;;
    --costs) costs="$2"; shift 2 ;;
    --horizon) horizon="$2"; shift 2 ;;
    --operator) operator="$2"; shift 2 ;;
    --seed) seed="$2"; shift 2 ;;
    --episodes) episodes="$2"; shift 2 ;;
    --config) config="$2"; shift 2 ;;
    --set) sets+=("$2"); shift 2 ;;
    --agents) agents="$2"; shift 2 ;;
    --name) name="$2"; shift 2 ;;
    --domain-id) domain="$2"; shift 2 ;;
    --discovery) discovery="$2"; shift 2 ;;
    --checkpoint-every) ckpt_every="$2"; shift 2 ;;
    --peer-timeout-ms) peer_timeout="$2"; shift 2 ;;
    --resume) resume=1; shift ;;
    --no-record) record=0; shift ;;
    --quiet) quiet=1; shift ;;
    -h|--help) usage; exit 0 ;;
    *) echo "train.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
done

case "$operator" in max|nash|maximin) ;; *) echo "train.sh: --operator $operator: expected max, nash or maximin" >&2; exit 2 ;; esac
[[ "$domain" =~ ^[0-9]+$ ]] || { echo "train.sh: domain id $domain is not a number" >&2; exit 2; }
discovery="$("$root/launch_scripts/discovery.sh" "$discovery" train.sh)" || exit 2

if [[ -n "$mock" ]]; then
  game_label="$(basename "${mock%.toml}")"
  episodes="${episodes:-300}"
  config="${config:-$root/nodes/config/mock.toml}"
else
  game_label="arms"
  episodes="${episodes:-1000}"
  config="${config:-$root/nodes/config/arms.toml}"
fi
name="${name:-$game_label-$operator-s$seed}"
[[ "$name" =~ ^[A-Za-z0-9._-]+$ ]] || { echo "train.sh: --name $name: use letters, digits, . _ -" >&2; exit 2; }
[[ -f "$config" ]] || { echo "train.sh: config $config not found" >&2; exit 2; }
run_dir="$root/runs/$name"
if [[ -e "$run_dir/returns.csv" && $resume -eq 0 ]]; then
  echo "train.sh: $run_dir already holds a run; use --resume to continue it or --name for a new one" >&2
  exit 2
fi

# Until the nodes run, a signal just ends the script (after the current build step).
trap 'echo "train.sh: interrupted before the run started" >&2; exit 130' INT TERM
"$root/launch_scripts/setup.sh"
packages=(-p qvec-nodes)
[[ -z "$mock" ]] && packages+=(-p qvec-sim-bridge)
echo "train.sh: building (cargo build --release ${packages[*]})" >&2
(cd "$root" && cargo build --release --quiet "${packages[@]}" --bins)
bin="$root/target/release"
if [[ -z "$mock" && ! -x "$bin/sim_bridge_node" ]]; then
  echo "train.sh: the MuJoCo DDS bridge (sim_bridge_node) is not built in this checkout yet; use --mock GAME" >&2
  exit 2
fi

mkdir -p "$run_dir/logs" "$run_dir/checkpoints"
run_id="$name"
common=(--domain-id "$domain" --discovery "$discovery" --run-id "$run_id" --peer-timeout-ms "$peer_timeout")

# Effective configuration, saved for eval.sh and the record.
agent_cfg=(--config "$config" --operator "$operator" --seed "$seed")
for s in "${sets[@]+"${sets[@]}"}"; do agent_cfg+=(--set "$s"); done
cp "$config" "$run_dir/config.toml"
{
  printf 'mock=%q\ncosts=%q\nhorizon=%q\noperator=%q\nseed=%q\nagents=%q\nconfig=%q\ndiscovery=%q\n' \
    "$mock" "$costs" "$horizon" "$operator" "$seed" "$agents" "$run_dir/config.toml" "$discovery"
  printf 'sets=(%s)\n' "$(for s in "${sets[@]+"${sets[@]}"}"; do printf '%q ' "$s"; done)"
} > "$run_dir/settings.env"

start_episode=0
resume_ckpt=""
if [[ $resume -eq 1 ]]; then
  # The newest episode checkpoint every agent has.
  best=""
  for f in "$run_dir"/checkpoints/agent0-ep*.ckpt; do
    [[ -e "$f" ]] || continue
    e="${f##*-ep}"; e="${e%.ckpt}"
    ok=1
    for ((i = 1; i < agents; i++)); do [[ -e "$run_dir/checkpoints/agent$i-ep$e.ckpt" ]] || ok=0; done
    [[ $ok -eq 1 ]] && best="$e"
  done
  if [[ -n "$best" ]]; then
    start_episode=$((10#$best))
    resume_ckpt="$best"
    echo "train.sh: resuming $name from episode $start_episode" >&2
    # Drop the rows of episodes that will be played again.
    for f in "$run_dir"/returns.csv "$run_dir"/agent*.csv; do
      [[ -f "$f" ]] && awk -F, -v s="$start_episode" 'NR == 1 || $1 < s' "$f" > "$f.tmp" && mv "$f.tmp" "$f"
    done
    [[ -f "$run_dir/joints.csv" ]] && awk -F, -v s="$start_episode" 'NR == 1 || $1 < s' "$run_dir/joints.csv" > "$run_dir/joints.csv.tmp" && mv "$run_dir/joints.csv.tmp" "$run_dir/joints.csv"
  else
    echo "train.sh: no common checkpoint in $run_dir/checkpoints; starting from episode 0" >&2
    rm -f "$run_dir"/returns.csv "$run_dir"/agent*.csv "$run_dir"/joints.csv
  fi
fi

pids=()
names=()
stopping=0
stop_children() {
  stopping=1
  for p in "${pids[@]+"${pids[@]}"}"; do kill -TERM "$p" 2>/dev/null || true; done
}
on_signal() {
  echo "" >&2
  echo "train.sh: stopping (agents write exit checkpoints to $run_dir/checkpoints)" >&2
  stop_children
}
trap on_signal INT TERM

launch() { # name, command...
  local n="$1"; shift
  "$@" > "$run_dir/logs/$n.log" 2>&1 &
  pids+=("$!")
  names+=("$n")
}

# The recorder first, so that it hears the run from its START on (bags/<name>.mcap; see docs/bags.md).
if [[ $record -eq 1 && -x "$bin/recorder" ]]; then
  mkdir -p "$root/bags"
  bag_name="$name"; [[ $start_episode -gt 0 ]] && bag_name="$name-from$start_episode" # a resumed run: its own bag
  rec=("${common[@]}" --output "$root/bags/$bag_name.mcap" --config-file "$run_dir/config.toml"
    --operator "$operator" --seed "$seed" --meta "sim=${mock:-mujoco}" --meta "agents=$agents")
  [[ -n "$costs" ]] && rec+=(--costs "$costs")
  for s in "${sets[@]+"${sets[@]}"}"; do rec+=(--set "$s"); done
  launch recorder "$bin/recorder" "${rec[@]}"
  wait_rec=(--wait-for-recorder) # the sim holds the run until the recorder is subscribed
fi
sim_args=("${common[@]}" "${wait_rec[@]+"${wait_rec[@]}"}" --episodes "$episodes" --start-episode "$start_episode" --progress-every 0
  --csv "$run_dir/returns.csv" --joint-log "$run_dir/joints.csv")
if [[ -n "$mock" ]]; then
  if [[ -f "$mock" ]]; then sim_args+=(--game-file "$mock"); else sim_args+=(--game "$mock"); fi
  [[ -n "$costs" ]] && sim_args+=(--costs "$costs")
  [[ -n "$horizon" ]] && sim_args+=(--horizon "$horizon")
  launch sim "$bin/mock_sim" "${sim_args[@]}"
else
  case "$costs" in
    "") ;;
    case1|case2) sim_args+=(--preset "$costs") ;;
    *) sim_args+=(--costs "$costs") ;;
  esac
  sim_args+=(--seed "$seed")
  launch sim "$bin/sim_bridge_node" "${sim_args[@]}"
fi
for ((i = 0; i < agents; i++)); do
  a=("${common[@]}" --agent-id "$i" "${agent_cfg[@]}" --checkpoint-dir "$run_dir/checkpoints"
    --checkpoint-every "$ckpt_every" --csv "$run_dir/agent$i.csv")
  [[ -n "$resume_ckpt" ]] && a+=(--resume "$run_dir/checkpoints/agent$i-ep$resume_ckpt.ckpt")
  launch "agent$i" "$bin/agent" "${a[@]}"
done
echo "train.sh: run $name on domain $domain (discovery $discovery): ${names[*]} (pids ${pids[*]}); logs in $run_dir/logs" >&2

# Progress: one line per second from the CSVs.
t0=$(date +%s)
last_shown=""
show_progress() {
  local r a
  r="$(tail -n 1 "$run_dir/returns.csv" 2>/dev/null || true)"
  a="$(tail -n 1 "$run_dir/agent0.csv" 2>/dev/null || true)"
  [[ -z "$r" || "$r" == episode* || "$r" == "$last_shown" ]] && return 0
  last_shown="$r"
  local now=$(($(date +%s) - t0)); ((now == 0)) && now=1
  local steps
  steps=$(awk -F, -v s="$start_episode" 'NR > 1 && $1 >= s {n += $2} END {print n + 0}' "$run_dir/returns.csv")
  awk -F, -v r="$r" -v a="$a" -v n="$agents" -v total="$episodes" -v sps="$((steps / now))" 'BEGIN {
    split(r, x, ","); split(a, y, ",");
    line = sprintf("episode %d/%d  returns", x[1] + 1, total);
    for (i = 0; i < n; i++) line = line sprintf(" %.2f", x[3 + i]);
    line = line sprintf("  total %.2f", x[3 + n]);
    if (y[1] == x[1]) line = line sprintf("  eps %.3f  updates %d  loss %.4f", y[4 + n], y[7 + n], y[8 + n]);
    printf "%s  %d steps/s\n", line, sps }'
}

status=0
declare -A rcs=()
reap() { # record the exit status of every child that has ended
  local idx p
  for idx in "${!pids[@]}"; do
    p="${pids[$idx]}"
    [[ -n "${rcs[$idx]+x}" ]] && continue
    kill -0 "$p" 2>/dev/null && continue
    local rc=0
    wait "$p" 2>/dev/null || rc=$?
    rcs[$idx]=$rc
    if [[ $rc -ne 0 && $stopping -eq 0 ]]; then
      # A failed node stops the run (the others notice over DDS too; make sure).
      echo "train.sh: ${names[$idx]} exited with status $rc" >&2
      status=1
      stop_children
    fi
  done
}
while :; do
  reap
  [[ $quiet -eq 0 ]] && show_progress
  [[ ${#rcs[@]} -eq ${#pids[@]} ]] && break
  sleep 1
done
for idx in "${!pids[@]}"; do [[ "${rcs[$idx]}" -ne 0 ]] && status=1; done
trap - INT TERM
[[ $quiet -eq 0 ]] && show_progress
for n in "${names[@]}"; do
  if grep -qE "^error" "$run_dir/logs/$n.log"; then
    echo "train.sh: $n: $(grep -E '^error' "$run_dir/logs/$n.log" | tail -n 1)" >&2
    status=1
  fi
done
if [[ $stopping -eq 1 && $status -eq 0 ]]; then
  echo "train.sh: stopped; continue with: launch_scripts/train.sh --name $name --resume $( [[ -n $mock ]] && echo "--mock $mock") --operator $operator --seed $seed --episodes $episodes" >&2
  exit 130
fi
if [[ $status -eq 0 ]]; then
  echo "train.sh: done: $run_dir (returns.csv, agent*.csv, checkpoints/)" >&2
else
  echo "train.sh: run $name failed; see $run_dir/logs/" >&2
fi
exit $status
