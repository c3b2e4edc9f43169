#!/usr/bin/env python3
"""Checks of the code's shape (docs/architecture.md): import circles between the files of a
crate, and functions over a length, outside tests.

Usage: launch_scripts/architecture.py [--max-lines N]   (default 100)

A circle is a loop in the graph whose edges are the `crate::MODULE` paths in a file's code
(`use` lines and paths alike; comments, doc comments and `#[cfg(test)] mod tests` not counted).
A function's length runs from its first line (doc comments excluded) to its closing brace.
Prints every circle and every function over the length; exits 1 if there is a circle."""
import collections, glob, os, re, sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CRATES = ["msgs/src", "nodes/core/src", "nodes/bag/src", "nodes/args/src", "nodes/tensorboard/src",
          "nodes/dds/src", "nodes/tools/src", "sim_bridge/scene/src", "sim_bridge/bridge/src"]


def code_of(path):
    text = open(path).read()
    text = re.sub(r"#\[cfg\(test\)\]\s*mod tests\s*\{.*", "", text, flags=re.S)
    return "\n".join(line.split("//")[0] for line in text.split("\n"))


def circles():
    found = []
    for crate in CRATES:
        base = os.path.join(ROOT, crate)
        files = [f for f in glob.glob(base + "/**/*.rs", recursive=True)
                 if "/bin/" not in f and os.path.basename(f) not in ("main.rs", "lib.rs")]
        mods = collections.defaultdict(list)
        for f in files:
            mods[os.path.relpath(f, base)[:-3].split("/")[0]].append(f)
        graph = collections.defaultdict(set)
        for m, fs in mods.items():
            for f in fs:
                code = code_of(f)
                names = re.findall(r"crate::(\w+)", code)
                for group in re.findall(r"use\s+crate::\{([^;]*)\};", code, flags=re.S):
                    names += re.findall(r"(?:^|[{,\s])(\w+)", group)
                graph[m].update(n for n in names if n in mods and n != m)
        seen = set()

        def walk(start, node, path):
            for n in sorted(graph[node]):
                if n == start and frozenset(path) not in seen:
                    seen.add(frozenset(path))
                    found.append(f"{crate}: " + " -> ".join(path + [start]))
                elif n not in path and len(path) < 8:
                    walk(start, n, path + [n])

        for m in sorted(mods):
            walk(m, m, [m])
    return found


def long_functions(limit):
    out = []
    for f in glob.glob(ROOT + "/**/*.rs", recursive=True):
        rel = os.path.relpath(f, ROOT)
        if rel.startswith(("target", "nodes/vendor", "tests/")) or "/tests/" in rel:
            continue
        lines = open(f).read().split("\n")
        end = next((i for i, l in enumerate(lines) if re.match(r"\s*#\[cfg\(test\)\]", l)), len(lines))
        i = 0
        while i < end:
            m = re.match(r"^(\s*)(pub(\([^)]*\))?\s+)?(const\s+)?(async\s+)?(unsafe\s+)?(extern \"C\"\s+)?fn\s+(\w+)", lines[i])
            if not m:
                i += 1
                continue
            indent, j = len(m.group(1)), i
            while j < end and not lines[j].rstrip().endswith(("{", ";")):
                j += 1
            if j >= end or lines[j].rstrip().endswith(";"):
                i += 1
                continue
            k = j + 1
            while k < end and not (lines[k].startswith(" " * indent + "}") and (len(lines[k]) == indent + 1 or lines[k][indent + 1] in " ;)")):
                k += 1
            if k - i + 1 > limit:
                out.append((k - i + 1, f"{rel}:{i + 1} {m.group(8)}"))
            i = k + 1
    return sorted(out, reverse=True)


def main():
    limit = int(sys.argv[sys.argv.index("--max-lines") + 1]) if "--max-lines" in sys.argv else 100
    found = circles()
    for c in found:
        print(f"circle: {c}")
    for n, where in long_functions(limit):
        print(f"long: {n} lines: {where}")
    print(f"architecture.py: {len(found)} circle(s), {len(long_functions(limit))} function(s) over {limit} lines")
    sys.exit(1 if found else 0)


if __name__ == "__main__":
    main()
