#!/usr/bin/env bash
# Create a DDS Security keystore for qvec-arms in the SROS2 layout, with openssl only
# (what `ros2 security create_keystore` and `create_enclave` make, plus per-role permissions):
#
#   DIR/public/identity_ca.cert.pem     identity CA: signs every participant's certificate
#   DIR/public/permissions_ca.cert.pem  permissions CA: signs governance and permissions
#   DIR/private/*.key.pem               the two CAs' keys (keep them off the robots)
#   DIR/enclaves/governance.{xml,p7s}   the domain's rules (below), signed
#   DIR/enclaves/qvec/<role>/           one enclave per node role, the six files ROS 2 reads:
#       identity_ca.cert.pem cert.pem key.pem permissions_ca.cert.pem governance.p7s permissions.p7s
#     (and permissions.xml, the unsigned text, for reading)
#
# Roles and what each may do (DDS topic names are ROS 2's "rt/" + the topic's full name):
#   agent_<i>  publishes q_values, agent_action, node_status; subscribes sim_state, q_values,
#              episode_control, node_status
#   sim        publishes sim_state, episode_control, node_status and the robot topics;
#              subscribes agent_action, episode_control, node_status (the mock sim and the
#              MuJoCo bridge alike)
#   recorder   subscribes every run topic; publishes only node_status (its own: the sim waits for
#              the recorder's "ready" before the first state, so that the bag misses nothing)
#   replay     publishes every run topic (it plays a bag back); subscribes none
#   observer   subscribes every run topic; publishes none (a dashboard, a monitoring script)
# The run topics are the five under the namespace and the standard robot topics the MuJoCo
# bridge publishes under their global names (rt/joint_states, rt/tf, rt/tf_static,
# rt/robot_description).
# Every role also has the ROS 2 plumbing a node makes: ros_discovery_info (both ways),
# rt/parameter_events (both ways), rt/rosout (publish), rt/clock (subscribe), and the parameter
# services of its own node names (requests rq<ns>/<node>/*, replies rr<ns>/<node>/*: agent_<i>;
# mock_sim and sim_bridge; recorder; replay; observer).
#
# Governance: no unauthenticated participant, join access control on; discovery, liveliness
# and whole RTPS messages encrypted with origin authentication; every topic read- and
# write-access-controlled, its submessages (DATA with the sample inside, HEARTBEAT, ACKNACK)
# encrypted with the writer's or reader's own key, which only matched, permitted endpoints
# receive (metadata_protection_kind); and each payload encrypted with the writer's key
# (data_protection_kind, --payload: ENCRYPT by default, SIGN, or NONE to leave it to the
# submessage protection; the cost of each is in docs/security.md).
#
# Keys are ECDSA P-256 (what RustDDS's built-in authentication takes) and unencrypted PKCS#8:
# RustDDS 0.15 cannot read a password-protected participant key, so protect key.pem by its file
# mode (0600) and the machine.
#
# Usage: launch_scripts/keystore.sh [--agents N] [--namespace /qvec] [--domains MIN-MAX]
#                                   [--payload ENCRYPT|SIGN|NONE] [--days D] [--force] DIR
set -euo pipefail

agents=2
namespace=/qvec
# The DDS Security schema for governance and permissions (DomainId: 0 to 230) is stricter than
# the RTPS port mapping (0-232); Cyclone DDS (ROS 2's rmw_cyclonedds) enforces it and refuses
# the whole file ("Can not parse governance file") if a range goes past 230.
domains=0-230
payload=ENCRYPT
days=3650
force=0
dir=""
usage() { sed -n '/^# Usage:/,/^set /p' "$0" | sed '$d; s/^# \{0,1\}//' >&2; exit 2; }
while [[ $# -gt 0 ]]; do
  case "$1" in
    --agents) agents="$2"; shift 2 ;;
    --namespace) namespace="$2"; shift 2 ;;
    --domains) domains="$2"; shift 2 ;;
    --payload) payload="$2"; shift 2 ;;
    --days) days="$2"; shift 2 ;;
    --force) force=1; shift ;;
    -h|--help) usage ;;
    -*) echo "keystore.sh: unknown option $1" >&2; usage ;;
    *) [[ -z "$dir" ]] || { echo "keystore.sh: one keystore folder, got $dir and $1" >&2; exit 2; }; dir="$1"; shift ;;
  esac
done
[[ -n "$dir" ]] || usage
[[ "$agents" =~ ^[1-9][0-9]*$ ]] || { echo "keystore.sh: --agents $agents: expected a whole number of agents >= 1" >&2; exit 2; }
[[ "$payload" =~ ^(ENCRYPT|SIGN|NONE)$ ]] || { echo "keystore.sh: --payload $payload: expected ENCRYPT, SIGN or NONE (the governance's data_protection_kind)" >&2; exit 2; }
[[ "$days" =~ ^[1-9][0-9]*$ ]] || { echo "keystore.sh: --days $days: expected a whole number of days >= 1" >&2; exit 2; }
[[ "$namespace" =~ ^/[A-Za-z0-9_/]*$ ]] || { echo "keystore.sh: --namespace $namespace: expected a ROS 2 namespace like /qvec" >&2; exit 2; }
[[ "$domains" =~ ^([0-9]+)-([0-9]+)$ ]] && (( BASH_REMATCH[1] <= BASH_REMATCH[2] && BASH_REMATCH[2] <= 230 )) ||
  { echo "keystore.sh: --domains $domains: expected MIN-MAX within 0-230 (the DDS Security schema's domain ids; Cyclone DDS refuses a governance or permissions file with ids above 230)" >&2; exit 2; }
dmin="${BASH_REMATCH[1]}"; dmax="${BASH_REMATCH[2]}"
command -v openssl >/dev/null || { echo "keystore.sh: needs openssl" >&2; exit 1; }
if [[ -e "$dir/enclaves" && $force -eq 0 ]]; then
  echo "keystore.sh: $dir already holds a keystore; --force replaces it (every enclave then needs the new files)" >&2
  exit 1
fi
ns="${namespace%/}"
umask 077
mkdir -p "$dir/public" "$dir/private" "$dir/enclaves"
rm -rf "$dir/enclaves/qvec"

# Validity of the permission grants, in the XSD's dateTime form.
# A day back, so that a host whose clock is a little behind still accepts the grants.
not_before=$(date -u -d "-1 day" +%Y-%m-%dT%H:%M:%S)
not_after=$(date -u -d "+$days days" +%Y-%m-%dT%H:%M:%S)

new_key() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null; }
new_ca() { # name subject
  new_key "$dir/private/$1.key.pem"
  openssl req -x509 -new -key "$dir/private/$1.key.pem" -subj "$2" -days "$days" -sha256 \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,digitalSignature,keyCertSign,cRLSign" \
    -out "$dir/public/$1.cert.pem"
}
sign() { # in out: S/MIME with the text in clear, as DDS Security and SROS2 sign documents
  openssl smime -sign -text -in "$1" -out "$2" -signer "$dir/public/permissions_ca.cert.pem" \
    -inkey "$dir/private/permissions_ca.key.pem"
}

new_ca identity_ca "/O=qvec-arms/CN=qvec-arms identity CA"
new_ca permissions_ca "/O=qvec-arms/CN=qvec-arms permissions CA"

cat >"$dir/enclaves/governance.xml" <<EOF
<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      <domains><id_range><min>$dmin</min><max>$dmax</max></id_range></domains>
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>ENCRYPT_WITH_ORIGIN_AUTHENTICATION</discovery_protection_kind>
      <liveliness_protection_kind>ENCRYPT_WITH_ORIGIN_AUTHENTICATION</liveliness_protection_kind>
      <rtps_protection_kind>ENCRYPT_WITH_ORIGIN_AUTHENTICATION</rtps_protection_kind>
      <topic_access_rules>
        <topic_rule>
          <topic_expression>*</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>true</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>ENCRYPT_WITH_ORIGIN_AUTHENTICATION</metadata_protection_kind>
          <data_protection_kind>$payload</data_protection_kind>
        </topic_rule>
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
EOF
sign "$dir/enclaves/governance.xml" "$dir/enclaves/governance.p7s"

topics() { # base names -> <topic> lines
  local t
  for t in "$@"; do printf '            <topic>%s</topic>\n' "$t"; done
}
robot_topics=(/joint_states /tf /tf_static /robot_description)
run_topics=(sim_state agent_action q_values episode_control node_status "${robot_topics[@]}")
dds_topic() { # a base name under the namespace, or a global name (/tf) -> the DDS topic name
  case "$1" in /*) echo "rt$1" ;; *) echo "rt$ns/$1" ;; esac
}
enclave() { # role "publish topics" "subscribe topics" "node names"
  # The subject is SROS2's: CN = the enclave's name (openssl's -subj wants its slashes escaped).
  local role="$1" e="$dir/enclaves/qvec/$1" subject="/CN=\\/qvec\\/$1" pub=() sub=() t
  for t in $2; do pub+=("$(dds_topic "$t")"); done
  for t in $3; do sub+=("$(dds_topic "$t")"); done
  for t in $4; do pub+=("rr$ns/$t/*"); sub+=("rq$ns/$t/*"); done
  mkdir -p "$e"
  new_key "$e/key.pem"
  openssl req -new -key "$e/key.pem" -subj "$subject" -out "$e/req.csr"
  openssl x509 -req -in "$e/req.csr" -CA "$dir/public/identity_ca.cert.pem" -CAkey "$dir/private/identity_ca.key.pem" \
    -set_serial "0x$(openssl rand -hex 8)" -days "$days" -sha256 -out "$e/cert.pem" 2>/dev/null
  rm -f "$e/req.csr"
  cp "$dir/public/identity_ca.cert.pem" "$dir/public/permissions_ca.cert.pem" "$dir/enclaves/governance.p7s" "$e/"
  cat >"$e/permissions.xml" <<EOF
<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">
  <permissions>
    <grant name="/qvec/$role">
      <subject_name>CN=/qvec/$role</subject_name>
      <validity><not_before>$not_before</not_before><not_after>$not_after</not_after></validity>
      <allow_rule>
        <domains><id_range><min>$dmin</min><max>$dmax</max></id_range></domains>
        <publish>
          <topics>
            <topic>ros_discovery_info</topic>
            <topic>rt/parameter_events</topic>
            <topic>rt/rosout</topic>
$(topics "${pub[@]}")
          </topics>
        </publish>
        <subscribe>
          <topics>
            <topic>ros_discovery_info</topic>
            <topic>rt/parameter_events</topic>
            <topic>rt/clock</topic>
$(topics "${sub[@]}")
          </topics>
        </subscribe>
      </allow_rule>
      <default>DENY</default>
    </grant>
  </permissions>
</dds>
EOF
  sign "$e/permissions.xml" "$e/permissions.p7s"
  chmod 0644 "$e"/*.pem "$e"/*.p7s "$e"/*.xml
  chmod 0600 "$e/key.pem"
}

for ((i = 0; i < agents; i++)); do
  enclave "agent_$i" "q_values agent_action node_status" "sim_state q_values episode_control node_status" "agent_$i"
done
enclave sim "sim_state episode_control node_status ${robot_topics[*]}" "agent_action episode_control node_status" "mock_sim sim_bridge"
enclave recorder node_status "${run_topics[*]}" recorder
enclave replay "${run_topics[*]}" "" replay
enclave observer "" "${run_topics[*]}" observer
chmod 0644 "$dir/public"/*.pem "$dir/enclaves/governance".*
chmod 0755 "$dir" "$dir/public" "$dir/enclaves" "$dir/enclaves/qvec" "$dir/enclaves/qvec"/*
echo "keystore.sh: keystore in $dir: enclaves $(cd "$dir/enclaves" && echo qvec/* | sed 's|qvec/|/qvec/|g'), topics under $ns, domains $dmin-$dmax, valid $days days" >&2
