#!/usr/bin/env bash
# The whole test suite on a fresh machine: native libraries (once), then every crate's tests,
# including the multi-process DDS system tests in tests/. Extra arguments go to `cargo test`.
#
# Every test binary runs even when one fails (--no-fail-fast), and the last line is one summary
# of all failures: the failed tests by name, and the test binaries that failed. The line before
# it gives the build's wall time and the slowest test binaries' (docs/tests.md keeps the table).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
launch_scripts/setup.sh
log="$(mktemp -t qvec-test-XXXXXX.log)"
trap 'rm -f "$log"' EXIT
set +e
started=$SECONDS
cargo test --workspace --no-fail-fast --no-run "$@" 2>&1 | tee "$log"
status=${PIPESTATUS[0]}
built=$((SECONDS - started))
if [[ $status -eq 0 ]]; then
  cargo test --workspace --no-fail-fast "$@" 2>&1 | tee -a "$log"
  status=${PIPESTATUS[0]}
fi
set -e
slowest=$(awk '/^ +Running /{name=$NF; sub(/^\(.*\//, "", name); sub(/-[0-9a-f]+\)$/, "", name)}
  /^ +Doc-tests /{name="doctests:" $2}
  /^test result: .* finished in /{t=$NF; sub(/s$/, "", t); printf "%d %s\n", t, name}' "$log" |
  sort -rn | head -8 | awk '{printf "%s%s %ss", (NR>1 ? ", " : ""), $2, $1}')
echo "test.sh: build ${built} s, tests $((SECONDS - started - built)) s; slowest test binaries: ${slowest:-none}"
tests=$(grep -E '^test .* \.\.\. FAILED$' "$log" | sed -E 's/^test (.*) \.\.\. FAILED$/\1/' | sort -u | paste -sd ' ' - || true)
targets=$(grep -E '^ +`[^`]+`$' "$log" | tr -d ' `' | paste -sd ' ' - || true)
passed=$(grep -cE '^test result: ok\.' "$log" || true)
if [[ $status -eq 0 ]]; then
  echo "test.sh: all passed ($passed test binaries)"
else
  echo "test.sh: FAILED (cargo test exit $status); failed tests: ${tests:-none named}; failed binaries: ${targets:-see above}"
fi
exit "$status"
