#!/usr/bin/env bash
# The project's Python environment, .deps/venv (git-ignored), with qvec-arms' own package
# `qvec_arms` (nodes/python: the scenes as PettingZoo environments, the Q-vector operators),
# built from the Rust crates by maturin and installed into it. Idempotent: a second call builds
# only what changed (cargo) and reinstalls the wheel only when it differs.
#
#   launch_scripts/setup_python.sh            # then: .deps/venv/bin/python -c "import qvec_arms"
#
# The venv holds maturin, numpy, gymnasium, pettingzoo and pytest from PyPI. QVEC_PROFILE picks
# the cargo profile of the build (default release; the test suite gives dev, to reuse its build).
# Prints the venv's python.
#
#   launch_scripts/setup_python.sh --peers    # also PyTorch and BenchMARL, for the MARL peers
#
# --peers adds torch 2.13.0 (PyPI's only Linux build, with its CUDA libraries: about 4 GB, though
# the peers train on the CPU), torchvision 0.28.0, and BenchMARL 1.5.2 with the TorchRL it takes
# (torchrl 0.11.1, tensordict 0.11.0; BenchMARL 1.5.2 needs torchrl < 0.12).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/launch_scripts/setup.sh"
venv="$root/.deps/venv"
py="$venv/bin/python"
profile="${QVEC_PROFILE:-release}"
peers=0
for arg in "$@"; do
  case "$arg" in
    --peers) peers=1 ;;
    *) echo "setup_python.sh: unknown option $arg (expected --peers or nothing)" >&2; exit 2 ;;
  esac
done
mkdir -p "$root/.deps"
# Tests run in parallel: one installer at a time.
exec 9> "$root/.deps/.venv.lock"
flock 9
stamp="$venv/.installed-pettingzoo-1.27-maturin-1.16"
if [[ ! -f "$stamp" ]]; then
  command -v python3 >/dev/null || { echo "setup_python.sh: python3 not found (needs Python 3.9+ with venv and pip)" >&2; exit 2; }
  echo "setup_python.sh: making the project's Python environment in $venv (maturin, numpy, gymnasium, pettingzoo, pytest)" >&2
  python3 -m venv "$venv"
  "$py" -m pip install --quiet --disable-pip-version-check "maturin==1.16.*" "numpy>=1.24,<3" "gymnasium>=1.0,<2" "pettingzoo==1.27.*" "pytest>=8,<10" >&2
  touch "$stamp"
fi
peers_stamp="$venv/.installed-peers-torch-2.13.0-benchmarl-1.5.2"
if [[ $peers -eq 1 && ! -f "$peers_stamp" ]]; then
  echo "setup_python.sh: installing PyTorch 2.13.0 and BenchMARL 1.5.2 into $venv (about 4 GB, once)" >&2
  "$py" -m pip install --quiet --disable-pip-version-check "torch==2.13.0" "torchvision==0.28.0" \
    "torchrl==0.11.1" "tensordict==0.11.0" "benchmarl==1.5.2" >&2
  touch "$peers_stamp"
fi
# Built again only when a source it is made of changed since the last install.
built="$venv/.qvec_arms-built-$profile"
if [[ ! -f "$built" || -n "$(find "$root/nodes/python" "$root/nodes/core" "$root/sim_bridge/scene" "$root/Cargo.lock" "$root/Cargo.toml" "$root/.cargo" \
      -newer "$built" -type f -not -path '*/__pycache__/*' -not -path "$root/nodes/python/tests/*" -print -quit)" ]]; then
  wheels="$root/target/wheels/$profile"
  rm -rf "$wheels"
  mkdir -p "$wheels"
  # maturin runs cargo (the workspace's .cargo/config.toml applies: LIBTORCH, MuJoCo, the flags).
  # The wheel is for this checkout: libtorch and libmujoco stay in .deps/ (the module's rpath),
  # not copied in (--auditwheel skip), and its tag is plain linux.
  (cd "$root" && "$venv/bin/maturin" build --quiet --profile "$profile" -m nodes/python/Cargo.toml -i "$py" --out "$wheels" \
    --auditwheel skip --compatibility linux >&2) ||
    { echo "setup_python.sh: the build of the Python package failed (maturin build --profile $profile -m nodes/python/Cargo.toml); see above" >&2; exit 1; }
  "$py" -m pip install --quiet --disable-pip-version-check --no-deps --force-reinstall "$wheels"/qvec_arms-*.whl >&2
  rm -f "$venv"/.qvec_arms-built-*
  touch "$built"
fi
echo "$py"
