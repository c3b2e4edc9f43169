#!/usr/bin/env python3
"""A Cyclone DDS peer (not RustDDS, not Rust) that joins a local qvec-arms run on loopback.

It subscribes to the run's /qvec/sim_state and /qvec/node_status with the ROS 2 type names,
and publishes a NodeStatus of its own every 0.5 s (run id "cyclone-peer", so the run's nodes
ignore it and count it as another run's message: proof that the other direction works too).
It stops once it has what it was asked to wait for, or at --seconds, whichever comes first, and
prints one JSON line with what it got:
  --want N          N sim states of the run decoded;
  --want-nodes A,B  a status heard from each of these nodes (the run's nodes publish theirs
                    every heartbeat, 500 ms by default, so a late joiner hears each within one);
  --want-ignored R  a status of node R counting at least one other-run message (ours).
SIGTERM ends it too (a test stops it once the run is over). The JSON line also counts the other
participants whose announcements (SPDP) it saw: evidence that it was there and discovering,
which a peer that gets nothing of a secured run needs to show.

Cyclone needs to be told what our default (LOCALHOST) discovery means, since the RustDDS nodes
send nothing by multicast and advertise only 127.0.0.1: the loopback interface, no multicast,
and unicast discovery to 127.0.0.1's participant ports. That is CYCLONE_LOCALHOST_XML below, and
this script puts it in CYCLONEDDS_URI unless the caller set one (docs/nodes.md, "Discovery").

  PYTHONPATH="$(launch_scripts/setup_pytools.sh --cyclone)" \
      python3 launch_scripts/cyclone_peer.py --domain-id 0 --run-id table1-nash-s0
"""
import argparse
import json
import os
import signal
import sys
import time
from dataclasses import dataclass

# Loopback only, no multicast, SPDP by unicast to the participant ports on 127.0.0.1 (index
# "auto" takes a free RTPS participant index, so the RustDDS nodes' announcements reach it).
CYCLONE_LOCALHOST_XML = """<CycloneDDS><Domain Id="any">
  <General><Interfaces><NetworkInterface name="lo"/></Interfaces><AllowMulticast>false</AllowMulticast></General>
  <Discovery><ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>30</MaxAutoParticipantIndex>
    <Peers><Peer address="127.0.0.1"/></Peers></Discovery>
</Domain></CycloneDDS>"""

os.environ.setdefault("CYCLONEDDS_URI", CYCLONE_LOCALHOST_XML)

from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsParticipant  # noqa: E402
from cyclonedds.core import Qos, Policy  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.idl import IdlStruct  # noqa: E402
from cyclonedds.idl.types import float32, float64, int32, sequence, uint8, uint32, uint64  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402
from cyclonedds.util import duration  # noqa: E402


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class JointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    header: Header
    name: sequence[str]
    position: sequence[float64]
    velocity: sequence[float64]
    effort: sequence[float64]


# msgs/msg/SimState.msg, field for field.
@dataclass
class SimState(IdlStruct, typename="qvec_msgs::msg::dds_::SimState_"):
    header: Header
    run_id: str
    episode: uint64
    step: uint64
    joint_state: JointState
    observation: sequence[float32]
    applied_actions: sequence[uint32]
    applied_joint_index: uint64
    rewards: sequence[float32]
    reward_term_names: sequence[str]
    reward_terms: sequence[float32]
    done: bool
    terminal: bool
    truncated: bool
    diagnostic_names: sequence[str]
    diagnostics: sequence[float64]


# msgs/msg/NodeStatus.msg.
@dataclass
class NodeStatus(IdlStruct, typename="qvec_msgs::msg::dds_::NodeStatus_"):
    header: Header
    run_id: str
    node_name: str
    role: str
    agent_id: int32
    state: uint8
    episode: uint64
    step: uint64
    steps_total: uint64
    updates: uint64
    other_run_ignored: uint64
    stale_ignored: uint64
    duplicates_ignored: uint64
    malformed_rejected: uint64
    config_digest: str
    reason: str


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "0")))
    ap.add_argument("--namespace", default="/qvec")
    ap.add_argument("--run-id", required=True)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--want", type=int, default=20, help="wait for this many sim states of the run")
    ap.add_argument("--want-nodes", default="", help="wait for a status from each of these nodes (comma-separated names)")
    ap.add_argument("--want-ignored", default="", help="wait for a status of this node counting an other-run message")
    a = ap.parse_args()
    want_nodes = {n for n in a.want_nodes.split(",") if n}

    # The run's QoS (nodes/dds/src/dds.rs Topic::qos): Reliable, KeepLast, Volatile.
    qos = Qos(Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)), Policy.History.KeepLast(16), Policy.Durability.Volatile)
    dp = DomainParticipant(a.domain_id)
    ns = a.namespace.rstrip("/")
    states = DataReader(dp, Topic(dp, f"rt{ns}/sim_state", SimState), qos=qos)
    status_topic = Topic(dp, f"rt{ns}/node_status", NodeStatus)
    statuses = DataReader(dp, status_topic, qos=qos)
    writer = DataWriter(dp, status_topic, qos=qos)
    participants = BuiltinDataReader(dp, BuiltinTopicDcpsParticipant)
    seen = set()
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(True))

    got_states, episodes, nodes, sent, ignored_by = 0, set(), set(), 0, {}
    t0 = time.time()
    last_sent = 0.0

    def done():
        return (got_states >= a.want and want_nodes <= nodes
                and (not a.want_ignored or ignored_by.get(a.want_ignored, 0) > 0))

    while time.time() - t0 < a.seconds and not done() and not stop:
        for p in participants.take(N=64):
            if p.key != dp.guid:
                seen.add(str(p.key))
        for s in states.take(N=64):
            if s.run_id == a.run_id:
                got_states += 1
                episodes.add(s.episode)
        for s in statuses.take(N=64):
            if s.run_id == a.run_id:
                nodes.add(s.node_name)
                ignored_by[s.node_name] = max(ignored_by.get(s.node_name, 0), s.other_run_ignored)
        # Our own heartbeat, of another run: the nodes must ignore it and count it.
        if time.time() - last_sent > 0.5:
            now = time.time()
            writer.write(NodeStatus(Header(Time(int(now), int((now % 1) * 1e9)), ""), "cyclone-peer", "cyclone_peer", "peer",
                                    -1, 3, 0, 0, 0, 0, 0, 0, 0, 0, "", ""))
            sent += 1
            last_sent = now
        time.sleep(0.01)
    print(json.dumps({"sim_states": got_states, "episodes": sorted(episodes), "nodes": sorted(nodes), "status_sent": sent,
                      "other_run_ignored": ignored_by, "complete": done(), "participants_seen": len(seen), "seconds": round(time.time() - t0, 2)}))
    sys.stdout.flush()


if __name__ == "__main__":
    main()
