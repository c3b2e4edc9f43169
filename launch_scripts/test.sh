#!/usr/bin/env bash
# The whole test suite on a fresh machine: native libraries (once), then every crate's tests,
# including the multi-process DDS system tests in tests/.
#
#   launch_scripts/test.sh [CARGO-TEST-ARGS] [-- TEST-BINARY-ARGS]
#
# The build comes first (`cargo test --workspace --no-run`, then the node binaries the system
# tests start, with the same features). The test binaries then run as `cargo test` runs them
# (each in its package's folder, each running its own tests in parallel), but QVEC_TEST_JOBS
# of them at a time (default 2), the slowest first: one binary alone leaves a core idle
# while its last long test runs, or while its nodes wait on one another (docs/tests.md).
# The doc tests run as one more job.
#
# Every test binary runs even when one fails, and each one's output is printed whole when it
# ends. The last line is one summary of all failures: the failed tests by name, and the test
# binaries that failed. The line before it gives the build's wall time, the tests' and the
# slowest test binaries' (docs/tests.md keeps the table).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
launch_scripts/setup.sh

cargo_args=() test_args=() after=0
for a in "$@"; do
  if [[ $after -eq 0 && $a == -- ]]; then after=1
  elif [[ $after -eq 0 ]]; then cargo_args+=("$a")
  else test_args+=("$a"); fi
done
jobs="${QVEC_TEST_JOBS:-2}"
[[ "$jobs" =~ ^[1-9][0-9]*$ ]] || { echo "test.sh: QVEC_TEST_JOBS=$jobs: expected a whole number >= 1" >&2; exit 2; }
profile=dev doc=1
for ((i = 0; i < ${#cargo_args[@]}; i++)); do
  case "${cargo_args[i]}" in
    --release) profile=release ;;
    --profile) profile="${cargo_args[i + 1]:-dev}" ;;
    --profile=*) profile="${cargo_args[i]#--profile=}" ;;
    --lib | --bin | --bin=* | --bins | --test | --test=* | --tests | --example* | --bench* | --doc | --all-targets) doc=0 ;;
  esac
done
cargo="$(command -v cargo)"

work="$(mktemp -d -t qvec-test-XXXXXX)"
trap 'rm -rf "$work"' EXIT
log="$work/all.log"
started=$SECONDS
set +e
cargo test --workspace --no-fail-fast --no-run --message-format=json-render-diagnostics "${cargo_args[@]}" \
  2>&1 >"$work/build.json" | tee "$log"
status=${PIPESTATUS[0]}
if [[ $status -eq 0 ]]; then
  # The node binaries the system tests start (tests/support.rs `bin`), built here so that no
  # test binary's time includes a build.
  cargo build --workspace --bins --profile "$profile" 2>&1 | tee -a "$log"
  status=${PIPESTATUS[0]}
fi
built=$((SECONDS - started))

failed=()
if [[ $status -eq 0 ]]; then
  # Test executables, each with its source (as cargo prints it) and its package's folder; the
  # binaries known to be slow first (docs/tests.md), so that no long one starts last.
  python3 - "$work/build.json" >"$work/plan" <<'EOF'
import json, os, sys
slow = ["physics_audit", "learning", "reproduce", "slurm", "bitwise", "python", "robustness", "cli", "security"]
units = []
for line in open(sys.argv[1]):
    m = json.loads(line) if line.startswith("{") else {}
    if m.get("reason") != "compiler-artifact" or not m.get("profile", {}).get("test") or not m.get("executable"):
        continue
    t, pkg = m["target"], os.path.dirname(m["manifest_path"])
    src = os.path.relpath(t["src_path"], pkg)
    shown = f"unittests {src}" if t["kind"] != ["test"] else src
    rank = slow.index(t["name"]) if t["name"] in slow and t["kind"] == ["test"] else len(slow)
    units.append((rank, t["name"], shown, pkg, os.path.relpath(m["executable"], os.getcwd()), os.path.relpath(t["src_path"], os.getcwd())))
for u in sorted(units, key=lambda u: u[:2]):
    print("\t".join(map(str, u[1:])))
EOF
  [[ -s "$work/plan" ]] || { echo "test.sh: the build listed no test binaries" | tee -a "$log"; status=1; }
fi

run_one() { # n pkg exe
  local n="$1" pkg="$2" exe="$3"
  (cd "$pkg" && CARGO="$cargo" CARGO_MANIFEST_DIR="$pkg" exec "$root/$exe" "${test_args[@]}") >"$work/$n.out" 2>&1
  echo $? >"$work/$n.rc"
}
run_doc() { # n
  cargo test --workspace --doc --no-fail-fast "${cargo_args[@]}" -- "${test_args[@]}" >"$work/$1.out" 2>&1
  echo $? >"$work/$1.rc"
}
declare -A shown_of=() source_of=() printed=()
flush() { # prints every binary that has ended, once
  local f n
  for f in "$work"/*.rc; do
    [[ -e "$f" ]] || continue
    n="$(basename "$f" .rc)"
    [[ -n "${printed[$n]:-}" ]] && continue
    printed[$n]=1
    { [[ $n == doc ]] || echo "     Running ${shown_of[$n]}"; cat "$work/$n.out"; } | tee -a "$log"
    [[ "$(cat "$f")" == 0 ]] || failed+=("${source_of[$n]}")
  done
}
if [[ $status -eq 0 ]]; then
  n=0
  while IFS=$'\t' read -r _name shown pkg exe source; do
    while [[ $(jobs -rp | wc -l) -ge $jobs ]]; do wait -n; flush; done
    n=$((n + 1))
    shown_of[$n]="$shown ($exe)" source_of[$n]="$source"
    run_one "$n" "$pkg" "$exe" &
  done <"$work/plan"
  if [[ $doc -eq 1 ]]; then
    while [[ $(jobs -rp | wc -l) -ge $jobs ]]; do wait -n; flush; done
    source_of[doc]="the doc tests"
    run_doc doc &
  fi
  wait
  flush
  [[ ${#failed[@]} -eq 0 ]] || status=101
fi
set -e

slowest=$(awk '/^ +Running /{name=$NF; sub(/^\(.*\//, "", name); sub(/-[0-9a-f]+\)$/, "", name)}
  /^ +Doc-tests /{name="doctests:" $2}
  /^test result: .* finished in /{t=$NF; sub(/s$/, "", t); printf "%d %s\n", t, name}' "$log" |
  sort -rn | head -8 | awk '{printf "%s%s %ss", (NR>1 ? ", " : ""), $2, $1}')
echo "test.sh: build ${built} s, tests $((SECONDS - started - built)) s ($jobs test binaries at a time); slowest test binaries: ${slowest:-none}"
tests=$(grep -E '^test .* \.\.\. FAILED$' "$log" | sed -E 's/^test (.*) \.\.\. FAILED$/\1/' | sort -u | paste -sd ' ' - || true)
passed=$(grep -cE '^test result: ok\.' "$log" || true)
if [[ $status -eq 0 ]]; then
  echo "test.sh: all passed ($passed test binaries)"
else
  binaries=$(printf '%s\n' "${failed[@]}" | paste -sd ',' - | sed 's/,/, /g')
  echo "test.sh: FAILED (exit $status); failed tests: ${tests:-none named}; failed binaries: ${binaries:-none (the build failed; see above)}"
fi
exit "$status"
