#!/usr/bin/env python3
"""The README's benchmark figures, written from docs/bench/nodes.json (`bench_nodes --suite`)
and docs/bench/arms_scaling.json (`bench_nodes --arms-scaling`).

    launch_scripts/bench_readme.py            # rewrite the block between the README's markers
    launch_scripts/bench_readme.py --check    # exit 1 if the README's block is not the file's

The block lies between `<!-- bench_nodes --suite: begin -->` and `<!-- ... end -->`; nothing
else of the README is touched. docs/performance.md explains every figure.
"""
import json
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
BEGIN = "<!-- bench_nodes --suite: begin (launch_scripts/bench_readme.py writes this block) -->"
END = "<!-- bench_nodes --suite: end -->"


def case_line(c):
    limit = c["limit"]["this_machine"]
    rounds = ", ".join(f"{r['ratio']:.2f}x" for r in c["rounds"])
    n = c["negotiation"]
    return (
        f"- {c['case']}, {c['episodes']} episodes: node system {c['node_steps_per_s']:.0f} vs in-process "
        f"{c['in_process_steps_per_s']:.0f} steps/s, **{c['ratio']:.2f}x** (median of rounds {rounds}); "
        f"the limit on {limit['cores']} cores {limit['vs_in_process']:.2f}x, of which the run reached "
        f"{100 * c['limit']['measured_share']:.0f} %; negotiation p50 {n['p50_us']} us, p99 {n['p99_us'] / 1000:.1f} ms"
    )


def block(doc):
    m = doc["machine"]
    lines = [
        BEGIN,
        f"From `docs/bench/nodes.json` (`bench_nodes --suite`, commit {doc['commit']}, {doc['build']}, "
        f"{m['cores']} cores, load {m['load_average_before']} before and {m['load_average_after']} after; "
        "each case in alternating rounds of the in-process runner and the node system, joint actions "
        f"identical in every round: {'yes' if all(c['joint_actions_identical'] for c in doc['cases']) else 'NO'}):",
    ]
    lines += [case_line(c) for c in doc["cases"]]
    rt = doc["round_trip"]
    for size in sorted({r["sample_bytes"] for r in rt}):
        ours = [r["p50_us"] for r in rt if r["implementation"] == "rustdds" and r["sample_bytes"] == size]
        theirs = [r["p50_us"] for r in rt if r["implementation"] == "ddsperf" and r["sample_bytes"] == size]
        # The rounds alternate the two, so the k-th of each were measured side by side.
        ratios = [o / t for o, t in zip(ours, theirs)]
        lines.append(
            f"- one round trip of a {size}-byte acting sample: ours {min(ours):.0f}-{max(ours):.0f} us p50, "
            f"Cyclone DDS's `ddsperf` {min(theirs):.0f}-{max(theirs):.0f} us ({min(ratios):.1f}-{max(ratios):.1f}x round by round)"
        )
    lines.append(END)
    return "\n".join(lines)


def arms_line(doc):
    parts = [
        f"{c['agents']} arms {c['node_steps_per_s']:.0f} vs {c['in_process_steps_per_s']:.0f} steps/s ({c['ratio']:.2f}x; limit "
        f"{c['limit']['this_machine']['vs_in_process']:.2f}x)"
        for c in doc["cases"]
    ]
    return f"- MuJoCo with more arms (`bench_nodes --arms-scaling`, commit {doc['commit']}, one round each, load {doc['machine']['load_average_before']}): " + ", ".join(parts)


def main():
    doc = json.loads((ROOT / "docs/bench/nodes.json").read_text())
    arms = json.loads((ROOT / "docs/bench/arms_scaling.json").read_text())
    readme = ROOT / "README.md"
    text = readme.read_text()
    if BEGIN not in text or END not in text:
        sys.exit(f"{readme}: no block between {BEGIN!r} and {END!r}")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    new = head + block(doc).replace(END, arms_line(arms) + "\n" + END) + tail
    if "--check" in sys.argv[1:]:
        if new != text:
            sys.exit("README.md's benchmark figures are not those of docs/bench/nodes.json: run launch_scripts/bench_readme.py")
        return
    readme.write_text(new)


if __name__ == "__main__":
    main()
