#!/usr/bin/env bash
# Build the Cyclone DDS test peer (secure_peer.c) against Debian's Cyclone DDS 0.10 with its DDS
# Security plugins (libddsc0debian, cyclonedds-dev, cyclonedds-tools: launch_scripts/setup.sh
# installs them). The message types come from msgs/ through msg2idl.py and Cyclone's idlc.
#   tests/cyclone/build.sh OUTDIR     -> prints OUTDIR/secure_peer
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
out="${1:?usage: tests/cyclone/build.sh OUTDIR}"
plugins=/usr/lib/x86_64-linux-gnu/libddsc0debian
missing=()
command -v idlc >/dev/null || missing+=("idlc (cyclonedds-tools)")
[[ -f /usr/include/dds/dds.h ]] || missing+=("/usr/include/dds/dds.h (cyclonedds-dev)")
[[ -f "$plugins/libdds_security_auth.so" ]] || missing+=("$plugins/libdds_security_auth.so (libddsc0debian)")
command -v cc >/dev/null || missing+=("a C compiler (cc)")
if [[ ${#missing[@]} -gt 0 ]]; then
  echo "tests/cyclone/build.sh: missing ${missing[*]}; launch_scripts/setup.sh installs them" >&2
  exit 1
fi
mkdir -p "$out"
python3 "$here/msg2idl.py" "$root/msgs" >"$out/qvec_msgs.idl"
(cd "$out" && idlc -x final qvec_msgs.idl) # final: as ROS 2 types are on the wire (plain CDR)
cc -O1 -Wall -Werror -DSECURITY_PLUGINS="\"$plugins\"" -I"$out" -o "$out/secure_peer.new" \
  "$here/secure_peer.c" "$out/qvec_msgs.c" -lddsc
mv "$out/secure_peer.new" "$out/secure_peer"
echo "$out/secure_peer"
