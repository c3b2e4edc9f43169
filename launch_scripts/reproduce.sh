#!/usr/bin/env bash
# Reproduce the paper's section IV experiments end to end (issue 6): for each cell (cost case x
# operator) and seed, train the two arms over DDS on the MuJoCo scene (train.sh), evaluate the
# greedy policy (eval.sh, the episode recorded to bags/), classify the behaviour
# (`qvec classify --expect CELL`, the one success rule: qvec_scene::behaviour::EXPECTED),
# then write OUT/results.md with the tables and the return plots. Interrupt with Ctrl-C; the
# same command resumes (finished runs are skipped, stopped ones continue from their checkpoints).
set -euo pipefail

# ---- Defaults (the reproduction's settings) ----------------------------------------------------
EPISODES=150          # training episodes per run
EVAL_EPISODES=5       # greedy evaluation episodes per run, each from its own reset noise (the behaviour: the most frequent class)
SEEDS=0,1,2,3,4,5
CELLS=case1-max,case1-nash,case1-maximin,case2-max,case2-nash,case2-maximin
DOMAIN_BASE=100       # run slot k uses DDS domain DOMAIN_BASE + k (4 participants each)
TAG=repro             # run names: TAG-CELL-sSEED-eEPISODES
# -------------------------------------------------------------------------------------------------

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
all_cells=(case1-max case1-nash case1-maximin case2-max case2-nash case2-maximin)

usage() {
  cat <<EOF
Usage: launch_scripts/reproduce.sh [options]

  --cells LIST       cells to run, comma-separated (default all six: $CELLS)
  --seeds LIST       seeds: "0,1,4", a range "2-5", or a count N for seeds 0..N-1 (default $SEEDS)
  --episodes N       training episodes per run (default $EPISODES)
  --eval-episodes N  greedy evaluation episodes per run (default $EVAL_EPISODES)
  --jobs N           runs in parallel (default nproc = $(nproc))
  --out DIR          where results.md, the plots (DIR/results/) and the per-run result markers
                     (DIR/results/runs/NAME.json) go (default docs)
  --tag NAME         run-name prefix (default $TAG): runs/NAME-CELL-sSEED-eEPISODES
  --domain-base N    DDS domain of run slot 0 (default $DOMAIN_BASE; slot k: N + k)
  --discovery RANGE  DDS discovery of every run: localhost (default; loopback only) | subnet | off
  --set KEY=VALUE    hyper-parameter override passed to train.sh (repeatable; part of the record)
  --redo             discard the selected runs' results and runs/ folders and train them again
  --report-only      only regenerate OUT/results.md from the markers
  --quiet            no progress lines
  -h, --help         this help

A run is done when OUT/results/runs/NAME.json exists (the classification, pass/fail and wall
times); a rerun skips it. An interrupted run resumes from its newest checkpoint (train.sh
--resume). Per-run log: runs/NAME/reproduce.log. Evaluation bag: bags/NAME-eval.mcap.
EOF
}

cells_arg="$CELLS" seeds_arg="$SEEDS" episodes="$EPISODES" eval_episodes="$EVAL_EPISODES"
jobs="$(nproc)" out="$root/docs" tag="$TAG" domain_base="$DOMAIN_BASE" discovery="" redo=0 report_only=0 quiet=0
sets=()
cmdline="launch_scripts/reproduce.sh$(printf ' %q' "$@")"
while [[ $# -gt 0 ]]; do
  case "$1" in
    --cells) cells_arg="$2"; shift 2 ;;
    --seeds) seeds_arg="$2"; shift 2 ;;
    --episodes) episodes="$2"; shift 2 ;;
    --eval-episodes) eval_episodes="$2"; shift 2 ;;
    --jobs) jobs="$2"; shift 2 ;;
    --out) out="$2"; shift 2 ;;
    --tag) tag="$2"; shift 2 ;;
    --domain-base) domain_base="$2"; shift 2 ;;
    --discovery) discovery="$2"; shift 2 ;;
    --set) sets+=("$2"); shift 2 ;;
    --redo) redo=1; shift ;;
    --report-only) report_only=1; shift ;;
    --quiet) quiet=1; shift ;;
    -h|--help) usage; exit 0 ;;
    *) echo "reproduce.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
done

die() { echo "reproduce.sh: $*" >&2; exit 2; }
for v in episodes eval_episodes jobs; do
  [[ "${!v}" =~ ^[0-9]+$ ]] && ((${!v} >= 1)) || die "--${v//_/-} ${!v}: expected a positive number"
done
[[ "$domain_base" =~ ^[0-9]+$ ]] || die "--domain-base $domain_base: expected a number"
discovery="$("$root/launch_scripts/discovery.sh" "$discovery" reproduce.sh)" || exit 2
[[ "$tag" =~ ^[A-Za-z0-9._]+$ ]] || die "--tag $tag: use letters, digits, . _"
((domain_base + jobs - 1 <= 232)) || die "--domain-base $domain_base + --jobs $jobs: DDS domains end at 232"
IFS=, read -r -a cells <<< "$cells_arg"
for c in "${cells[@]}"; do
  [[ " ${all_cells[*]} " == *" $c "* ]] || die "--cells: unknown cell $c; expected some of ${all_cells[*]}"
done
seeds=()
if [[ "$seeds_arg" =~ ^[0-9]+$ ]]; then
  for ((s = 0; s < seeds_arg; s++)); do seeds+=("$s"); done
elif [[ "$seeds_arg" =~ ^([0-9]+)-([0-9]+)$ ]]; then
  for ((s = BASH_REMATCH[1]; s <= BASH_REMATCH[2]; s++)); do seeds+=("$s"); done
else
  IFS=, read -r -a seeds <<< "$seeds_arg"
  for s in "${seeds[@]}"; do [[ "$s" =~ ^[0-9]+$ ]] || die "--seeds $seeds_arg: expected N, A-B or a comma list"; done
fi
((${#seeds[@]} > 0)) || die "--seeds $seeds_arg: no seeds"
mkdir -p "$out"
out="$(cd "$out" && pwd)"
res="$out/results"
mkdir -p "$res/runs"
bin="$root/target/release"

run_name() { echo "$tag-$1-s$2-e$episodes"; } # cell seed
marker() { echo "$res/runs/$(run_name "$1" "$2").json"; }
costs_of() { echo "${1%%-*}"; }               # case1 | case2
operator_of() { echo "${1#*-}"; }
rows() { local f="$1"; [[ -f "$f" ]] && echo $(($(wc -l < "$f") - 1)) || echo 0; }

# ---- One run: train (or resume), evaluate, classify, write the marker -------------------------
run_one() { # cell seed slot
  local cell="$1" seed="$2" slot="$3"
  local name domain run_dir child="" rc=0 t0 t1 t2
  name="$(run_name "$cell" "$seed")"
  domain=$((domain_base + slot))
  run_dir="$root/runs/$name"
  trap 'if [[ -n "$child" ]]; then kill -TERM "$child" 2>/dev/null || true; wait "$child" 2>/dev/null || true; fi; exit 130' TERM INT
  step() { "$@" & child=$!; rc=0; wait "$child" || rc=$?; child=""; return "$rc"; }
  echo "reproduce.sh: $name on domain $domain"
  t0=$(date +%s)
  local setargs=()
  for s in "${sets[@]+"${sets[@]}"}"; do setargs+=(--set "$s"); done
  local train=("$root/launch_scripts/train.sh" --costs "$(costs_of "$cell")" --operator "$(operator_of "$cell")"
    --seed "$seed" --episodes "$episodes" --name "$name" --domain-id "$domain" --discovery "$discovery" --quiet "${setargs[@]+"${setargs[@]}"}")
  if [[ "$(rows "$run_dir/returns.csv")" -ge "$episodes" && -f "$run_dir/checkpoints/agent0-last.ckpt" && -f "$run_dir/checkpoints/agent1-last.ckpt" ]]; then
    echo "reproduce.sh: $name already trained ($episodes episodes)"
  else
    echo train > "$run_dir/reproduce.phase"
    if [[ -f "$run_dir/returns.csv" ]]; then train+=(--resume); fi
    if ! step "${train[@]}"; then
      # A node that fails at the very end (see the eval retry below) leaves a complete run.
      if [[ "$(rows "$run_dir/returns.csv")" -ge "$episodes" && -f "$run_dir/checkpoints/agent0-last.ckpt" && -f "$run_dir/checkpoints/agent1-last.ckpt" ]]; then
        echo "reproduce.sh: $name: train.sh reported status $rc after the last episode; the run is complete, going on"
      else
        echo "reproduce.sh: $name: train.sh failed (status $rc)"; return 1
      fi
    fi
    [[ "$(rows "$run_dir/returns.csv")" -ge "$episodes" ]] || { echo "reproduce.sh: $name: training stopped before episode $episodes"; return 1; }
  fi
  t1=$(date +%s)
  echo eval > "$run_dir/reproduce.phase"
  # Up to 3 tries: at the end of a run an agent can see its peer's STOPPED "finished" status
  # before the sim's STOP and stop with an error (a race between two topics in the nodes).
  local try
  for try in 1 2 3; do
    step "$root/launch_scripts/eval.sh" --name "$name" --episodes "$eval_episodes" --domain-id "$domain" --discovery "$discovery" --bag "$root/bags/$name-eval.mcap" && break
    echo "reproduce.sh: $name: eval.sh failed (status $rc, try $try of 3)"
    ((try == 3)) && return 1
    sleep 2
  done
  t2=$(date +%s)
  local json
  json="$("$bin/qvec" classify "$root/bags/$name-eval.mcap" --expect "$cell")" || { echo "reproduce.sh: $name: classify failed"; return 1; }
  # Training wall time: this call's, or (a resumed run) the episodes' summed wall times if larger.
  local train_s=$((t1 - t0)) ep_s
  ep_s="$(awk -F, 'NR > 1 {s += $NF} END {printf "%d", s}' "$run_dir/returns.csv")"
  ((ep_s > train_s)) && train_s=$ep_s
  jq -c --arg name "$name" --arg cell "$cell" --argjson seed "$seed" --argjson episodes "$episodes" \
    --argjson train_s "$train_s" --argjson eval_s "$((t2 - t1))" --argjson domain "$domain" --arg root "$root/" \
    '.source |= ltrimstr($root) | . + {name: $name, cell: $cell, seed: $seed, train_episodes: $episodes, train_wall_s: $train_s, eval_wall_s: $eval_s, domain: $domain}' \
    <<< "$json" > "$(marker "$cell" "$seed").tmp"
  mv "$(marker "$cell" "$seed").tmp" "$(marker "$cell" "$seed")"
  rm -f "$run_dir/reproduce.phase"
  echo "reproduce.sh: $name done: $json"
}

# ---- results.md from the markers ---------------------------------------------------------------
fmt_dur() { local s="$1"; printf '%dh%02dm%02ds' $((s / 3600)) $((s % 3600 / 60)) $((s % 60)); }

write_results() {
  local md="$out/results.md" tmp="$out/results.md.tmp" c s m any=0 total_wall=0
  {
    echo "# Reproduction of the paper's section IV (issue 6)"
    echo
    echo "Generated by \`launch_scripts/reproduce.sh\` on $(date -u '+%Y-%m-%d %H:%M UTC') from the per-run results in"
    echo "\`${res#"$root"/}/runs/\`; do not edit by hand. Runs: \`runs/$tag-CELL-sSEED-e$episodes\`, evaluation bags"
    echo "\`bags/$tag-CELL-sSEED-e$episodes-eval.mcap\`. Training: $episodes episodes per run; evaluation: $eval_episodes greedy"
    echo "episode(s) per run, each from its own reset noise; a run's behaviour is the most frequent class of its"
    echo "episodes, shown with its share (\"4/5\"). Behaviour classes and thresholds: \`qvec_scene::behaviour\` (outcome-aware:"
    echo "an arm lifted when its joint-2 travel reached 0.1 rad *and* its handle rose 3 cm; \"both\" needs the pot 5 cm up"
    echo "at the end, never tilted past 15 deg, both grasps held; one then the other: the later arm's lift starts after"
    echo "the earlier one reached 80 % of its travel; an episode whose pot was thrown (> 3 cm in one step), fell, tipped"
    echo "past 60 deg or slipped out of a grasp is \"dropped\" and never passes). Success rule:"
    echo "\`qvec_scene::behaviour::EXPECTED\` (\`qvec expect\`). Bar: 5 of 6 seeds."
    echo
    echo "| cell | c | operator | expected | observed per seed (share of episodes) | success | dropped episodes | final pot height (m) | final tilt (deg) | return left | return right |"
    echo "|---|---|---|---|---|---|---|---|---|---|---|"
    for c in "${all_cells[@]}"; do
      local files=()
      for m in "$res"/runs/"$tag-$c"-s*-e"$episodes".json; do if [[ -f "$m" ]]; then files+=("$m"); fi; done
      local costs op exp
      costs="$( [[ $c == case1-* ]] && echo '(-5,-5)' || echo '(0,-5)')"; op="$(operator_of "$c")"
      exp="$("$bin/qvec" expect "$c")"
      if ((${#files[@]} == 0)); then
        echo "| $c | $costs | $op | $exp | not run | - | - | - | - | - | - |"
        continue
      fi
      any=1
      jq -s -r --arg c "$c" --arg costs "$costs" --arg op "$op" --arg exp "$exp" '
        sort_by(.seed) as $r | ($r | length) as $n |
        def mean(f): ($r | map(f) | add / $n);
        "| \($c) | \($costs) | \($op) | \($exp) | " +
        ($r | map("s\(.seed): \(.label) \(.share // "1/1") \(if .pass then "✓" else "✗" end)") | join(", ")) +
        " | \($r | map(select(.pass)) | length)/\($n) | \($r | map(.dropped_episodes // 0) | add) | \(mean(.final_pot_height_m) * 1000 | round / 1000) | \(mean(.final_tilt_deg) * 10 | round / 10) | \(mean(.returns[0]) | round) | \(mean(.returns[1]) | round) |"
      ' "${files[@]}"
    done
    echo
    for c in "${all_cells[@]}"; do
      local files=() runs=()
      for m in "$res"/runs/"$tag-$c"-s*-e"$episodes".json; do if [[ -f "$m" ]]; then files+=("$m"); fi; done
      ((${#files[@]} == 0)) && continue
      echo "## $c"
      echo
      echo "Expected: $("$bin/qvec" expect "$c")."
      echo
      echo "| seed | behaviour | share | episodes | pass | dropped | final pot height (m) | final tilt (deg) | max tilt (deg) | return left | return right | max joint-2 travel (rad) | lift start step (left, right) | train wall | eval wall |"
      echo "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
      jq -s -r 'sort_by(.seed)[] |
        "| \(.seed) | \(.label) | \(.share // "1/1") | \(.per_episode | join(" ")) | \(if .pass then "yes" else "no" end) | \(.dropped_episodes // 0)\(if (.dropped // []) | length > 0 then ": " + ((.dropped // []) | map("ep \(.episode) \(.why)") | join("; ")) else "" end) | \(.final_pot_height_m * 1000 | round / 1000) | \(.final_tilt_deg * 10 | round / 10) | \((.max_tilt_deg // 0) * 10 | round / 10) | \(.returns[0] | round) | \(.returns[1] | round) | \(.max_j2_travel | map(. * 1000 | round / 1000) | join(", ")) | \(.lift_start_step | map(if . == null then "-" else tostring end) | join(", ")) | \(.train_wall_s) s | \(.eval_wall_s) s |"' "${files[@]}"
      echo
      for m in "${files[@]}"; do
        local n; n="$(jq -r .name "$m")"
        if [[ -f "$root/runs/$n/returns.csv" ]]; then runs+=("$root/runs/$n"); fi
      done
      local png="$res/$tag-$c-e$episodes.png" smooth=$((episodes < 10 ? 1 : 10)) err
      if ((${#runs[@]} > 0)) && err="$("$bin/bag" plot "${runs[@]}" --smooth "$smooth" --title "$c: training returns, ${#runs[@]} seed(s), mean and band" -o "$png" 2>&1)"; then
        echo "![training returns $c](${png#"$out"/})"
        echo
        echo "Training returns per episode over the seeds (moving average of $smooth): left arm orange, right arm green, total blue."
      else
        echo "Plot not drawn: ${err:-no runs/ folders of these runs on this machine}"
      fi
      echo
    done
    if ((any)); then
      total_wall="$(jq -s 'map(.train_wall_s + .eval_wall_s) | add' "$res"/runs/"$tag"-*-e"$episodes".json)"
      local first_bag all_m=("$res"/runs/"$tag"-*-e"$episodes".json)
      first_bag="$(jq -r .source "${all_m[0]}")"
      [[ "$first_bag" == /* ]] || first_bag="$root/$first_bag"
      echo "## Hyper-parameters"
      echo
      echo "Agents (the effective \`qvec_core::Config\` of the runs, from the evaluation bag's metadata; \`seed\` and"
      echo "\`operator\` are per run)$( ((${#sets[@]})) && printf '; overrides: `%s`' "${sets[*]}"):"
      echo
      echo '```toml'
      if [[ -f "$first_bag" ]]; then
        "$bin/bag" summary --full "$first_bag" | awk '/^--- qvec_run.config_toml/ {on = 1; next} /^--- / {on = 0} on && !/^(seed|operator) = /'
      else
        echo "# (bag $first_bag not on this machine)"
      fi
      echo '```'
      echo
      echo "Scene (\`qvec scene-config --costs case1\`; case2 differs only in \`costs = [0.0, -5.0]\`):"
      echo
      echo '```toml'
      "$bin/qvec" scene-config --costs case1
      echo '```'
      echo
      echo "## Wall time and machine"
      echo
      echo "- sum of the runs' train + eval wall times: $(fmt_dur "$total_wall") ($(jq -s length "$res"/runs/"$tag"-*-e"$episodes".json) runs)"
      echo "- this invocation: $(fmt_dur $(($(date +%s) - start_time))) with --jobs $jobs"
      echo "- machine: $(nproc) cores ($(awk -F': ' '/model name/ {print $2; exit}' /proc/cpuinfo)), $(awk '/MemTotal/ {printf "%.0f GB", $2 / 1e6}' /proc/meminfo) RAM, $(uname -sr), load average at the end $(cut -d' ' -f1-3 /proc/loadavg)"
      echo "- git commit $(git -C "$root" rev-parse --short HEAD 2>/dev/null || echo unknown)$(git -C "$root" diff --quiet 2>/dev/null || echo ' (with uncommitted changes)')"
      echo
      echo "## Command"
      echo
      echo '```sh'
      echo "$cmdline"
      echo '```'
    fi
  } > "$tmp"
  mv "$tmp" "$md"
  echo "reproduce.sh: wrote ${md#"$root"/}" >&2
}

start_time=$(date +%s)
command -v jq > /dev/null || die "jq is needed (apt-get install jq)"
if ((report_only)); then
  write_results
  exit 0
fi

"$root/launch_scripts/setup.sh"
echo "reproduce.sh: building (cargo build --release -p qvec-nodes -p qvec-sim-bridge -p qvec-tools --bins)" >&2
(cd "$root" && cargo build --release --quiet -p qvec-nodes -p qvec-sim-bridge -p qvec-tools --bins)

# ---- The queue ---------------------------------------------------------------------------------
queue=() done_before=0
for c in "${cells[@]}"; do
  for s in "${seeds[@]}"; do
    n="$(run_name "$c" "$s")"
    if ((redo)); then rm -rf "${root:?}/runs/$n" "$(marker "$c" "$s")" "$root/bags/$n"*.mcap; fi
    if [[ -f "$(marker "$c" "$s")" ]]; then done_before=$((done_before + 1)); else queue+=("$c $s"); fi
  done
done
total=$((${#cells[@]} * ${#seeds[@]}))
echo "reproduce.sh: $total runs ($done_before done before), ${#queue[@]} to go, $jobs in parallel, $episodes episodes each; results in ${out#"$root"/}/results.md" >&2

set -m # each run in its own process group: Ctrl-C reaches this script only, which stops them
declare -A slot_pid=() slot_run=() slot_t0=() slot_ep0=()
finished=0 failed=0 stopping=0 ep_done=0 ep_time=0
failures=()
on_signal() {
  stopping=1
  echo "" >&2
  echo "reproduce.sh: stopping the running runs (they resume from their checkpoints on the next call)" >&2
  for k in "${!slot_pid[@]}"; do kill -TERM -- "-${slot_pid[$k]}" 2>/dev/null || true; done
}
trap on_signal INT TERM

start_run() { # slot
  local k="$1" c s n
  read -r c s <<< "${queue[0]}"
  queue=("${queue[@]:1}")
  n="$(run_name "$c" "$s")"
  mkdir -p "$root/runs/$n"
  run_one "$c" "$s" "$k" < /dev/null > "$root/runs/$n/reproduce.log" 2>&1 &
  slot_pid[$k]=$!
  slot_run[$k]="$c $s"
  slot_t0[$k]=$(date +%s)
  slot_ep0[$k]="$(rows "$root/runs/$n/returns.csv")"
}

last_line="" last_print=0
progress() {
  ((quiet)) && return 0
  local now parts=() k c s n e ep_run=0 t_run=0 remaining=0 eta="?"
  now=$(date +%s)
  for k in $(printf '%s\n' "${!slot_run[@]}" | sort -n); do
    read -r c s <<< "${slot_run[$k]}"
    n="$(run_name "$c" "$s")"
    e="$(rows "$root/runs/$n/returns.csv")"
    if [[ "$(cat "$root/runs/$n/reproduce.phase" 2>/dev/null)" == eval ]]; then parts+=("$c s$s eval")
    else parts+=("$c s$s ep $e/$episodes"); fi
    ep_run=$((ep_run + e - slot_ep0[$k])); t_run=$((t_run + now - slot_t0[$k]))
    remaining=$((remaining + episodes - e))
  done
  remaining=$((remaining + ${#queue[@]} * episodes))
  local eps=$((ep_done + ep_run)) secs=$((ep_time + t_run)) par=$jobs
  ((par > ${#slot_run[@]} + ${#queue[@]})) && par=$((${#slot_run[@]} + ${#queue[@]}))
  if ((eps > 0 && par > 0)); then eta="$(fmt_dur $((remaining * secs / eps / par)))"; fi
  local running="none"
  ((${#parts[@]})) && running="$(printf '%s, ' "${parts[@]}")" && running="${running%, }"
  local line="done $((done_before + finished))/$total (failed $failed) | running: $running | ETA $eta"
  if [[ "$line" != "$last_line" && $((now - last_print)) -ge 5 ]] || ((now - last_print >= 60)); then
    echo "[$(date +%H:%M:%S)] $line" >&2
    last_line="$line" last_print=$now
  fi
}

while :; do
  for k in "${!slot_pid[@]}"; do
    p="${slot_pid[$k]}"
    kill -0 "$p" 2>/dev/null && continue
    rc=0; wait "$p" 2>/dev/null || rc=$?
    read -r c s <<< "${slot_run[$k]}"
    n="$(run_name "$c" "$s")"
    e="$(rows "$root/runs/$n/returns.csv")"
    ep_done=$((ep_done + e - slot_ep0[$k])); ep_time=$((ep_time + $(date +%s) - slot_t0[$k]))
    if [[ -f "$(marker "$c" "$s")" ]]; then
      finished=$((finished + 1))
      ((quiet)) || echo "[$(date +%H:%M:%S)] $n: $(jq -r '"\(.label) (\(if .pass then "pass" else "fail" end); expected \(.expected)), pot \(.final_pot_height_m) m, tilt \(.final_tilt_deg) deg"' "$(marker "$c" "$s")")" >&2
    elif ((stopping == 0)); then
      failed=$((failed + 1))
      failures+=("$n")
      echo "[$(date +%H:%M:%S)] $n failed (status $rc): $(tail -n 3 "$root/runs/$n/reproduce.log" | tr '\n' ' ')" >&2
    fi
    unset "slot_pid[$k]" "slot_run[$k]"
  done
  if ((stopping == 0)); then
    for ((k = 0; k < jobs; k++)); do
      ((${#queue[@]} == 0)) && break
      [[ -n "${slot_pid[$k]+x}" ]] && continue
      start_run "$k"
    done
  fi
  ((${#slot_pid[@]} == 0)) && { ((stopping)) || ((${#queue[@]} == 0)); } && break
  progress
  sleep 1
done
trap - INT TERM
write_results
if ((stopping)); then
  echo "reproduce.sh: interrupted; $((done_before + finished))/$total runs done. Run the same command again to resume." >&2
  exit 130
fi
passed="$(cat "$res"/runs/"$tag"-*-e"$episodes".json 2>/dev/null | jq -s 'map(select(.pass)) | length')"
echo "reproduce.sh: $((done_before + finished))/$total runs done, $failed failed${failures[*]:+ (${failures[*]})}; $passed pass the expected behaviour; see ${out#"$root"/}/results.md" >&2
((failed == 0))
