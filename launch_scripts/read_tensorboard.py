#!/usr/bin/env python3
"""Read TensorBoard event folders with TensorBoard's own reader (EventAccumulator), which knows
nothing of qvec-arms, and print every scalar series.

    PYTHONPATH="$(launch_scripts/setup_pytools.sh --tensorboard)" python3 launch_scripts/read_tensorboard.py runs/NAME/tensorboard [--json]

Each subfolder (sim, agent0, ...) is one TensorBoard run. `--json` prints one object:
{run: {tag: [[step, value], ...]}} for tests. Exit 1 if a folder holds no scalars.
"""
import json
import os
import sys

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator


def read(folder):
    acc = EventAccumulator(folder, size_guidance={"scalars": 0})
    acc.Reload()
    return {tag: [[e.step, e.value] for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def main(argv):
    as_json = "--json" in argv
    roots = [a for a in argv if a != "--json"]
    if not roots:
        print(__doc__, file=sys.stderr)
        return 2
    out = {}
    for root in roots:
        for name in sorted(os.listdir(root)):
            if os.path.isdir(os.path.join(root, name)):
                out[name] = read(os.path.join(root, name))
    if as_json:
        print(json.dumps(out))
    else:
        for run, tags in out.items():
            for tag, points in sorted(tags.items()):
                print(f"{run:<8} {tag:<34} {len(points):>5} points, last {points[-1][1]:.6g} at step {points[-1][0]}")
    return 0 if out and all(out.values()) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
