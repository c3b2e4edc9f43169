#!/usr/bin/env python3
"""Decode every message of MCAP bags with a reader that knows nothing of qvec-arms: the PyPI
packages `mcap` and `mcap-ros2-support`, using only the schemas embedded in the file.

    PYTHONPATH="$(launch_scripts/setup_pytools.sh)" python3 launch_scripts/check_bag.py BAG...

Prints per topic the message count and the first decoded message's fields; exits 1 if a message
does not decode (or a bag has none), 0 otherwise. `--json` prints one JSON object per bag
(counts, and per topic the first message as plain values) for tests.
"""
import json
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def plain(v):
    """A decoded ROS 2 message (dynamic class) as plain Python values."""
    if hasattr(v, "__slots__"):
        return {k: plain(getattr(v, k)) for k in v.__slots__}
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    if isinstance(v, (bytes, bytearray)):
        return list(v)
    return v


def check(path):
    counts, first, profile = {}, {}, None
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        profile = header.profile
        summary = reader.get_summary()
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            if schema.encoding != "ros2msg" or channel.message_encoding != "cdr":
                raise SystemExit(f"{path}: {channel.topic}: schema {schema.encoding!r}, messages {channel.message_encoding!r}")
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic not in first:
                first[channel.topic] = {"schema": schema.name, "log_time": message.log_time, "message": plain(decoded)}
    total = sum(counts.values())
    stats = summary.statistics.message_count if summary and summary.statistics else None
    return {"path": path, "profile": profile, "messages": total, "statistics_message_count": stats,
            "counts": counts, "metadata": sorted(metadata), "first": first}


def main(argv):
    as_json = "--json" in argv
    paths = [a for a in argv if a != "--json"]
    if not paths:
        print(__doc__, file=sys.stderr)
        return 2
    ok = True
    for p in paths:
        r = check(p)
        ok &= r["messages"] > 0
        if as_json:
            print(json.dumps(r))
            continue
        print(f"{p}: profile {r['profile']!r}, {r['messages']} messages decoded, metadata {r['metadata']}")
        for topic, n in sorted(r["counts"].items()):
            m = r["first"][topic]
            fields = ", ".join(f"{k}={v!r}"[:60] for k, v in list(m["message"].items())[:6])
            print(f"  {topic:<28} {n:>8}  {m['schema']}: {fields}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
