#!/usr/bin/env bash
# One-time, idempotent set-up of the native libraries this workspace links against.
#
#   libtorch 2.13.0 for `tch` 0.26        <- PyPI wheel torch==2.13.0 (torch/lib, torch/include)
#   libcudart/libcupti 13 that libtorch_cpu.so names as needed
#                                         <- PyPI wheels nvidia-cuda-runtime, nvidia-cuda-cupti
#   libmujoco 3.17.0 for `mujoco-rs` 7.0  <- PyPI wheel mujoco==3.17.0 (mujoco/libmujoco.so.3.17.0)
#   fonts-dejavu-core, iproute2, nftables, OpenSSL, EGL/Mesa  <- Debian packages, only where missing
#
# The libraries go under .deps/ (git-ignored). .cargo/config.toml points LIBTORCH and
# MUJOCO_DYNAMIC_LINK_DIR there and bakes an rpath into every binary, so nothing has to be
# exported by the user. A stamp file makes a second run take well under a second.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
deps="$root/.deps"
py="$deps/py"
torch_version=2.13.0
mujoco_version=3.17.0
stamp="$deps/.installed-torch-$torch_version-mujoco-$mujoco_version"

# Debian packages the project's tools and tests need, installed only where missing:
#   fonts-dejavu-core  the return plots' font (bag plot, the results page); the plot test draws
#   iproute2           `ip netns`, for the tests that run nodes in network namespaces of their own
#   nftables           `nft`, random packet loss inside such a namespace (launch_scripts/netns_loss.sh)
#   tcpdump            a capture inside such a namespace (the fragmentation tests count DATA_FRAGs)
#   libssl-dev pkg-config
#                      OpenSSL, for DDS Security (RustDDS's security plugins, the enclave checks)
#   libddsc0debian cyclonedds-dev cyclonedds-tools
#                      Cyclone DDS 0.10 with its DDS Security plugins, headers and idlc: the secured
#                      Cyclone DDS peer of the security tests (tests/cyclone/build.sh)
#   slurmctld slurmd slurm-client munge
#                      Slurm 22.05 and munge: `qvec reproduce --launcher slurm` and its tests, which
#                      start a one-host cluster of their own (launch_scripts/slurm_cluster.sh)
#   libegl1 libegl-mesa0 libgl1-mesa-dri
#                      offscreen rendering (`qvec render`, the results page's frames, the render
#                      test): EGL and Mesa's software rasteriser, so no GPU or display is needed
apt_install() { # package: what it is for
  local pkg="$1" why="$2"
  if [[ $(id -u) -eq 0 ]] && command -v apt-get >/dev/null; then
    echo "setup.sh: installing $pkg ($why; apt-get)" >&2
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$pkg" >/dev/null 2>&1 ||
      { apt-get update -qq >/dev/null 2>&1 && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$pkg" >/dev/null; } ||
      { echo "setup.sh: apt-get could not install $pkg; install it by hand ($why)" >&2; exit 1; }
  else
    echo "setup.sh: $pkg is missing and this user cannot apt-get it; install it ($why)" >&2
    exit 1
  fi
}
[[ -f /usr/share/fonts/truetype/dejavu/DejaVuSans.ttf || -n "${QVEC_PLOT_FONT:-}" ]] ||
  apt_install fonts-dejavu-core "the font of the return plots"
command -v ip >/dev/null || apt_install iproute2 "the network-namespace tests"
command -v nft >/dev/null || [[ -x /usr/sbin/nft ]] || apt_install nftables "packet loss in a network namespace"
command -v tcpdump >/dev/null || [[ -x /usr/bin/tcpdump || -x /usr/sbin/tcpdump ]] || apt_install tcpdump "the capture that shows which samples crossed a link in fragments"
command -v pkg-config >/dev/null || apt_install pkg-config "finding OpenSSL for the DDS Security build"
pkg-config --exists openssl 2>/dev/null || apt_install libssl-dev "OpenSSL, for DDS Security"
egl_lib() { ldconfig -p 2>/dev/null | grep -q "$1" || compgen -G "/usr/lib/*/$1" >/dev/null; }
[[ -f /usr/lib/x86_64-linux-gnu/libddsc0debian/libdds_security_auth.so ]] || apt_install libddsc0debian "Cyclone DDS with its DDS Security plugins (the secured Cyclone peer test)"
[[ -f /usr/include/dds/dds.h ]] || apt_install cyclonedds-dev "Cyclone DDS headers (the secured Cyclone peer test)"
command -v idlc >/dev/null || apt_install cyclonedds-tools "Cyclone DDS's idlc (the secured Cyclone peer test)"
command -v cc >/dev/null || apt_install gcc "a C compiler (the secured Cyclone peer test)"
for p in slurmctld slurmd; do [[ -x /usr/sbin/$p ]] || apt_install $p "Slurm, for qvec reproduce --launcher slurm and its tests"; done
command -v sbatch >/dev/null || apt_install slurm-client "Slurm's sbatch, squeue, scontrol (qvec reproduce --launcher slurm)"
[[ -x /usr/sbin/munged ]] || apt_install munge "munge, Slurm's authentication (the Slurm tests' cluster)"
egl_lib libEGL.so.1 || apt_install libegl1 "EGL, for offscreen rendering"
egl_lib libEGL_mesa.so.0 || apt_install libegl-mesa0 "Mesa's EGL, for offscreen rendering without a GPU"
compgen -G "/usr/lib/*/dri/swrast_dri.so" >/dev/null || apt_install libgl1-mesa-dri "Mesa's software rasteriser, for offscreen rendering"

if [[ -f "$stamp" && -f "$py/torch/lib/libtorch_cpu.so" && -e "$deps/mujoco/libmujoco.so" ]]; then
  exit 0
fi

python="${PYTHON:-python3}"
command -v "$python" >/dev/null || { echo "setup.sh: need python3 with pip to fetch libtorch and libmujoco" >&2; exit 1; }

# Only the wheels whose libraries we link, each with --no-deps: torch's own dependencies are the
# CUDA stack (cuBLAS, cuDNN, NCCL, ...) and triton, 3.4 GB that a CPU build never loads. The one
# exception is libtorch_cpu.so itself, which names libcudart.so.13 and libcupti.so.13 as needed
# (its RPATH looks in ../../nvidia/cu13/lib): the versions below are the ones torch 2.13.0's
# cuda-toolkit==13.0.3 pins. No pip cache either: 1.3 GB installed instead of 5 GB plus a cache,
# on CI machines whose disk can be nearly full.
need_mb=3000 # the torch wheel (0.9 GB) while it is unpacked (1.3 GB), with room to spare
mkdir -p "$py"
free_mb=$(df -Pm "$py" | awk 'NR == 2 { print $4 }')
if [[ -n "$free_mb" && "$free_mb" -lt "$need_mb" ]]; then
  echo "setup.sh: $free_mb MB free on the disk of $py; installing libtorch and libmujoco needs about $need_mb MB (and the build about 6 GB more)" >&2
  exit 1
fi
echo "setup.sh: installing torch==$torch_version and mujoco==$mujoco_version into $py (a few minutes, once)" >&2
"$python" -m pip install --quiet --disable-pip-version-check --no-warn-script-location --no-cache-dir --root-user-action=ignore \
  --no-deps --target "$py" --upgrade "torch==$torch_version" "mujoco==$mujoco_version" \
  "nvidia-cuda-runtime==13.0.96" "nvidia-cuda-cupti==13.0.85" ||
  { echo "setup.sh: pip could not install the wheels into $py ($(df -Pm "$py" | awk 'NR == 2 { print $4 }') MB free now)" >&2; exit 1; }

# mujoco-rs wants a folder holding a plain `libmujoco.so`; the wheel ships only the versioned name.
mkdir -p "$deps/mujoco"
ln -sfn "../py/mujoco/libmujoco.so.$mujoco_version" "$deps/mujoco/libmujoco.so"
ln -sfn "../py/mujoco/libmujoco.so.$mujoco_version" "$deps/mujoco/libmujoco.so.$mujoco_version"
test -f "$py/torch/lib/libtorch_cpu.so" || { echo "setup.sh: torch wheel has no lib/libtorch_cpu.so under $py/torch" >&2; exit 1; }
test -f "$py/nvidia/cu13/lib/libcudart.so.13" || { echo "setup.sh: nvidia-cuda-runtime wheel has no nvidia/cu13/lib/libcudart.so.13 under $py" >&2; exit 1; }
test -e "$deps/mujoco/libmujoco.so" || { echo "setup.sh: mujoco wheel has no libmujoco.so.$mujoco_version" >&2; exit 1; }
touch "$stamp"
echo "setup.sh: done" >&2
