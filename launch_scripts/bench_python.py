#!/usr/bin/env python3
"""The pot lift's speed from Python (qvec_arms' PettingZoo env) against the Rust env, and
robosuite's TwoArmLift for scale, measured side by side in one invocation (a benchmark, never a
timed test).

    .deps/venv/bin/python launch_scripts/bench_python.py [--episodes 20] [--rounds 7] [--robosuite] [--out docs/bench/python.json]

Each round times, in turn, the same work in both: `qvec bench --episodes N` (the Rust env: N
episodes of 100 control steps with both arms lifting, the scene's busiest contact set; resets
timed apart) and the Python env stepping the same joint actions through
`pot_lift_env(preset="case1")` (resets timed apart too). The ratio of a round is Python's control
steps/s over Rust's; the report gives every round, their median and the machine's load. With
--robosuite, robosuite 1.5.2 (in a venv of its own, .deps/robosuite-venv, made on first use with
mujoco 3.3.0: robosuite 1.5 fails on mujoco 4) times TwoArmLift with two UR5e arms and its default
controller, no rendering, at its default 20 Hz control: control steps/s and simulated seconds per
second, beside ours (one of our control steps is 0.25 s of simulated time). --robosuite-python PY
uses another Python that has robosuite. Run it on a quiet machine: it says the load before and
after.
"""

import argparse
import json
import os
import platform
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LIFT = 2  # qvec_scene::LIFT: joint 2 elevates

ROBOSUITE = r"""
import sys, time, json
import numpy as np
import robosuite as suite
steps = int(sys.argv[1])
env = suite.make("TwoArmLift", robots=["UR5e", "UR5e"], has_renderer=False, has_offscreen_renderer=False,
                 use_camera_obs=False, control_freq=20, horizon=steps + 10)
env.reset()
low, high = env.action_spec
a = np.zeros_like(low)
t = time.perf_counter()
for _ in range(steps):
    env.step(a)
dt = time.perf_counter() - t
print(json.dumps({"steps": steps, "seconds": dt, "control_freq": 20, "timestep": float(env.sim.model.opt.timestep),
                  "robosuite": suite.__version__}))
"""


def robosuite_python():
    """The Python of .deps/robosuite-venv, made on first use."""
    venv = ROOT / ".deps/robosuite-venv"
    py = venv / "bin/python"
    if not (venv / ".installed-robosuite-1.5.2-mujoco-3.3.0").exists():
        print(f"bench_python.py: making {venv} (robosuite 1.5.2, mujoco 3.3.0)", file=sys.stderr)
        subprocess.run([sys.executable, "-m", "venv", "--clear", str(venv)], check=True)
        pip = [str(py), "-m", "pip", "install", "--quiet", "--disable-pip-version-check"]
        subprocess.run(pip + ["robosuite==1.5.2"], check=True)
        subprocess.run([str(py), "-m", "pip", "uninstall", "--yes", "--quiet", "mujoco", "mujoco-core", "mujoco-studio", "mujoco-studio-wasm"], check=True)
        subprocess.run(pip + ["--no-deps", "mujoco==3.3.0"], check=True)
        (venv / ".installed-robosuite-1.5.2-mujoco-3.3.0").touch()
    return str(py)


def rust_rate(episodes):
    qvec = ROOT / "target/release/qvec"
    out = subprocess.run([str(qvec), "bench", "--episodes", str(episodes)], capture_output=True, text=True, check=True).stdout
    m = re.search(r"environment: ([0-9.]+) control steps/s", out)
    if not m:
        raise SystemExit(f"qvec bench printed no rate:\n{out}")
    return float(m.group(1))


class _Timed:
    """The native env with its step timed: what of a Python step is the Rust scene's own."""

    def __init__(self, native):
        self._native, self.seconds = native, 0.0

    def step(self, joint):
        t = time.perf_counter()
        r = self._native.step(joint)
        self.seconds += time.perf_counter() - t
        return r

    def __getattr__(self, name):
        return getattr(self._native, name)


def python_rate(episodes):
    """Control steps/s of the PettingZoo env, and the share of its step time spent outside the
    native step (the Python wrapper: the action checks, the dictionaries, the observations)."""
    from qvec_arms import pot_lift_env

    env = pot_lift_env(preset="case1")
    native = env._native = _Timed(env._native)
    stepping, inside, steps = 0.0, 0.0, 0
    for e in range(episodes):
        env.reset(seed=0, options={"episode": e})
        actions = {a: LIFT for a in env.possible_agents}
        native.seconds, t = 0.0, time.perf_counter()
        while env.agents:
            env.step(actions)
            steps += 1
        stepping += time.perf_counter() - t
        inside += native.seconds
    return steps / stepping, 1.0 - inside / stepping


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--robosuite", action="store_true", help="time robosuite's TwoArmLift too (.deps/robosuite-venv)")
    ap.add_argument("--robosuite-python", help="a Python interpreter with robosuite installed (implies --robosuite)")
    ap.add_argument("--robosuite-steps", type=int, default=2000)
    ap.add_argument("--out", default=str(ROOT / "docs/bench/python.json"))
    a = ap.parse_args()
    if a.episodes < 1 or a.rounds < 1:
        raise SystemExit(f"--episodes {a.episodes}, --rounds {a.rounds}: expected at least 1 each")
    # Both sides in the release build of this checkout: the Rust env's binary, and the module,
    # which the test suite leaves installed in its dev build (setup_python.sh installs the
    # release one again, or does nothing when it is installed).
    print("bench_python.py: the release build of qvec and of qvec_arms", file=sys.stderr, flush=True)
    subprocess.run(["cargo", "build", "--quiet", "--release", "--workspace", "--bins"], cwd=ROOT, check=True)
    subprocess.run([str(ROOT / "launch_scripts/setup_python.sh")], env={**os.environ, "QVEC_PROFILE": "release"}, check=True, stdout=subprocess.DEVNULL)
    load_before = os.getloadavg()
    rounds = []
    for r in range(a.rounds):
        rust = rust_rate(a.episodes)
        py, wrapper = python_rate(a.episodes)
        rounds.append({"rust_steps_per_s": rust, "python_steps_per_s": py, "ratio": py / rust, "python_wrapper_share": wrapper})
        print(f"round {r + 1}: Rust {rust:.1f} control steps/s, Python {py:.1f}: {py / rust:.3f}x; the Python wrapper {100 * wrapper:.1f} % of a step", flush=True)
    ratio = statistics.median(x["ratio"] for x in rounds)
    wrapper = statistics.median(x["python_wrapper_share"] for x in rounds)
    print(f"the Python wrapper's share of a step (median): {100 * wrapper:.1f} %: the rest is the native step, the Rust scene's", flush=True)
    report = {
        "command": " ".join([Path(sys.argv[0]).name] + sys.argv[1:]),
        "git_commit": subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip(),
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version()},
        "load_before": load_before,
        "episodes": a.episodes,
        "rounds": rounds,
        "median_ratio_python_over_rust": ratio,
        "median_python_wrapper_share": wrapper,
        "target": ">= 0.9x the Rust env",
        "build": "release (target/release/qvec; qvec_arms by setup_python.sh with QVEC_PROFILE=release)",
    }
    if a.robosuite or a.robosuite_python:
        rs_py = a.robosuite_python or robosuite_python()
        out = subprocess.run([rs_py, "-c", ROBOSUITE, str(a.robosuite_steps)], capture_output=True, text=True)
        if out.returncode != 0:
            raise SystemExit(f"robosuite ({rs_py}) failed:\n{out.stderr[-3000:]}")
        rs = json.loads(out.stdout.strip().splitlines()[-1])
        rs_rate = rs["steps"] / rs["seconds"]
        ours = statistics.median(x["python_steps_per_s"] for x in rounds)
        report["robosuite"] = dict(rs, control_steps_per_s=rs_rate, simulated_s_per_s=rs_rate / rs["control_freq"])
        report["ours_simulated_s_per_s"] = ours * 0.25
        print(f"robosuite {rs['robosuite']} TwoArmLift: {rs_rate:.1f} control steps/s at {rs['control_freq']} Hz = "
              f"{rs_rate / rs['control_freq']:.2f} simulated s/s; ours from Python {ours * 0.25:.2f} simulated s/s "
              f"({ours * 0.25 / (rs_rate / rs['control_freq']):.1f}x)")
    report["load_after"] = os.getloadavg()
    print(f"median Python / Rust: {ratio:.3f}x (load {load_before[0]:.2f} before, {report['load_after'][0]:.2f} after)")
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(report, indent=1) + "\n")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
