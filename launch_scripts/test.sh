#!/usr/bin/env bash
# The whole test suite on a fresh machine: native libraries (once), then every crate's tests,
# including the multi-process DDS system tests in tests/. Extra arguments go to `cargo test`.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
launch_scripts/setup.sh
# A fresh build gains nothing from incremental data (1.6 GB of it); set CARGO_INCREMENTAL=1 to keep it.
export CARGO_INCREMENTAL="${CARGO_INCREMENTAL:-0}"
exec cargo test --workspace "$@"
