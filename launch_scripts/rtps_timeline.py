#!/usr/bin/env python3
"""Where a DDS round trip's time goes on the wire: reads a loopback capture (tcpdump -i lo -w F
udp) of `dds_pingpong` on one domain and prints, per round trip, the RTPS traffic (DATA,
HEARTBEAT, ACKNACK datagrams and to whom) and the two reaction times: the ponger's, from the
ping's first DATA datagram to the pong's, and the pinger's, from the pong's to the next ping's.
Both include the receiving participant's event loop, the reader's hand-over to the node's
thread, the node's decode and publish, and the writer's hand-over to the event loop.

    tcpdump -i lo -w rt.pcap udp &  ... dds_pingpong --role pong/ping --domain-id D ...
    python3 launch_scripts/rtps_timeline.py rt.pcap --domain D [--json]

Standard library only; the classic pcap format with Ethernet (lo) or Linux cooked framing.
"""
import json
import struct
import sys

SUB = {0x06: "ACKNACK", 0x07: "HEARTBEAT", 0x08: "GAP", 0x09: "INFO_TS", 0x0E: "INFO_DST", 0x15: "DATA", 0x16: "DATA_FRAG"}


def packets(path, lo, hi):
    data = open(path, "rb").read()
    link = struct.unpack("<I", data[20:24])[0]
    l2 = {1: 14, 113: 16}.get(link)
    if l2 is None:
        sys.exit(f"{path}: link type {link}; expected Ethernet (1) or Linux cooked (113)")
    off = 24
    while off + 16 <= len(data):
        ts, tu, incl, _ = struct.unpack("<IIII", data[off:off + 16])
        off += 16
        pkt = data[off:off + incl]
        off += incl
        ip = pkt[l2:]
        udp = ip[(ip[0] & 15) * 4:]
        sport, dport = struct.unpack(">HH", udp[:4])
        payload = udp[8:]
        if payload[:4] != b"RTPS" or not lo <= dport < hi:
            continue
        prefix = payload[8:20].hex()
        subs, p = [], 20
        while p + 4 <= len(payload):
            sid, flags = payload[p], payload[p + 1]
            ln = struct.unpack("<H" if flags & 1 else ">H", payload[p + 2:p + 4])[0]
            body = payload[p + 4:p + 4 + ln]
            if sid == 0x15:
                hi_sn, lo_sn = struct.unpack("<iI", body[12:20])
                subs.append(("DATA", body[8:12].hex(), (hi_sn << 32) + lo_sn))
            else:
                subs.append((SUB.get(sid, hex(sid)), None, None))
            if ln == 0:
                break
            p += 4 + ln
        yield ts + tu / 1e6, prefix, dport, subs


def main(argv):
    if not argv or "--domain" not in argv:
        print(__doc__, file=sys.stderr)
        return 2
    path, domain = argv[0], int(argv[argv.index("--domain") + 1])
    lo = 7400 + 250 * domain  # RTPS 2.5 9.6.1.1: PB + DG * domain
    rows = list(packets(path, lo, lo + 250))
    # User-traffic DATA of the two busiest writers: the ping's and the pong's.
    data = [(t, pre, w, sn, dport) for t, pre, dport, subs in rows for (k, w, sn) in subs if k == "DATA" and w and int(w[-2:], 16) in (0x02, 0x03)]
    writers = {}
    for t, pre, w, sn, _ in data:
        writers[(pre, w)] = writers.get((pre, w), 0) + 1
    (a, _), (b, _) = sorted(writers.items(), key=lambda kv: -kv[1])[:2]
    first = {}
    dests = {}
    for t, pre, w, sn, dport in data:
        first.setdefault(((pre, w), sn), t)
        dests.setdefault(((pre, w), sn), set()).add(dport)
    # Whichever writer's samples come first is the pinger.
    ping, pong = (a, b) if min(t for (k, _), t in first.items() if k == a) < min(t for (k, _), t in first.items() if k == b) else (b, a)
    ps = sorted((t, sn) for (k, sn), t in first.items() if k == ping)
    qs = sorted((t, sn) for (k, sn), t in first.items() if k == pong)
    pong_react, ping_react = [], []
    j = 0
    for i, (t, _) in enumerate(ps):
        while j < len(qs) and qs[j][0] < t:
            j += 1
        if j < len(qs):
            pong_react.append((qs[j][0] - t) * 1e6)
            if i + 1 < len(ps):
                ping_react.append((ps[i + 1][0] - qs[j][0]) * 1e6)
    kinds = {}
    for _, _, _, subs in rows:
        for k, _, _ in subs:
            kinds[k] = kinds.get(k, 0) + 1
    rounds = len(ps)
    med = lambda v: sorted(v)[len(v) // 2] if v else None
    out = {
        "round_trips": rounds,
        "datagrams_per_round_trip": round(len(rows) / max(rounds, 1), 2),
        "submessages_per_round_trip": {k: round(v / max(rounds, 1), 2) for k, v in sorted(kinds.items())},
        "destinations_per_sample": med([len(d) for d in dests.values()]),
        "ponger_reaction_us_p50": med(pong_react),
        "pinger_reaction_us_p50": med(ping_react),
    }
    if "--json" in argv:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k:28} {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
