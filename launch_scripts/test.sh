#!/usr/bin/env bash
# The whole test suite on a fresh machine: native libraries (once), then every crate's tests,
# including the multi-process DDS system tests in tests/. Extra arguments go to `cargo test`.
#
# Every test binary runs even when one fails (--no-fail-fast), and the last line is one summary
# of all failures: the failed tests by name, and the test binaries that failed.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
launch_scripts/setup.sh
log="$(mktemp -t qvec-test-XXXXXX.log)"
trap 'rm -f "$log"' EXIT
set +e
cargo test --workspace --no-fail-fast "$@" 2>&1 | tee "$log"
status=${PIPESTATUS[0]}
set -e
tests=$(grep -E '^test .* \.\.\. FAILED$' "$log" | sed -E 's/^test (.*) \.\.\. FAILED$/\1/' | sort -u | paste -sd ' ' - || true)
targets=$(grep -E '^ +`[^`]+`$' "$log" | tr -d ' `' | paste -sd ' ' - || true)
passed=$(grep -cE '^test result: ok\.' "$log" || true)
if [[ $status -eq 0 ]]; then
  echo "test.sh: all passed ($passed test binaries)"
else
  echo "test.sh: FAILED (cargo test exit $status); failed tests: ${tests:-none named}; failed binaries: ${targets:-see above}"
fi
exit "$status"
