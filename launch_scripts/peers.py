"""The MARL peers on our scene: BenchMARL's IQL, VDN and QMIX (and MAPPO) trained on the
two-arm case 1 and case 2 scenes at our runs' budget, their greedy evaluation episodes recorded
into our MCAP layout and classified by the reproduction's behaviour classes; then docs/peers.md,
beside our operators' cells (docs/results/runs). Resumes: a run whose result is there with the
same settings is not run again. Run it through launch_scripts/peers.sh (it installs what it needs).

    launch_scripts/peers.sh                                  # every run not yet done, then the page
    launch_scripts/peers.sh --algorithms qmix --presets case1 --seeds 0-0
    launch_scripts/peers.sh --report-only                    # the page from the results there

Each run: `Experiment(task=POT_LIFT(preset), algorithm=<its BenchMARL defaults>, model=MLP
defaults, seed=s, config=qvec_arms.benchmarl.experiment_config(frames))` with one torch thread
(as each of our agents has one libtorch thread); then the trained policy, greedy, on episodes
0..4 of seed s (the reset noise our evaluations face), recorded into bags/peers-NAME-eval.mcap.
Results go to docs/peers/runs/NAME.json, the page to docs/peers.md.
"""

import argparse
import hashlib
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ALGORITHMS = ["iql", "vdn", "qmix", "mappo"]
PRESETS = ["case1", "case2"]
# What the paper predicts for each case, the operators' cells, and the baselines we wrote.
OUR_CELLS = ["max", "nash", "maximin", "welfare", "independent"]
# The paper's rules, whose cells predict a behaviour (the baselines predict none).
RULES = ["max", "nash", "maximin"]
EPISODE_STEPS = 100


def seeds_of(text):
    """'A-B' (seeds A to B) or a comma list, as `qvec reproduce --seeds`."""
    try:
        if "-" in text:
            a, b = text.split("-", 1)
            out = list(range(int(a), int(b) + 1))
        else:
            out = [int(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seeds {text!r}: expected A-B (seeds A to B) or a comma list like 0,1,4")
    if not out or min(out) < 0:
        raise argparse.ArgumentTypeError(f"--seeds {text!r}: expected at least one seed, each >= 0")
    return out


def names_of(allowed):
    def parse(text):
        out = [x.strip() for x in text.split(",") if x.strip()]
        bad = [x for x in out if x not in allowed]
        if bad or not out:
            raise argparse.ArgumentTypeError(f"{text!r}: expected a comma list of {', '.join(allowed)}")
        return out

    return parse


def algorithm_config(name):
    from benchmarl.algorithms import IqlConfig, MappoConfig, QmixConfig, VdnConfig

    return {"iql": IqlConfig, "vdn": VdnConfig, "qmix": QmixConfig, "mappo": MappoConfig}[name].get_from_yaml()


def run_name(algorithm, preset, seed, frames):
    return f"peers-{algorithm}-{preset}-s{seed}-f{frames}"


def settings_of(args, algorithm):
    """What a result must have been made with to count as done (resume reruns anything else)."""
    import benchmarl
    import torch
    import torchrl

    from qvec_arms.benchmarl import experiment_config

    cfg = experiment_config(args.frames, "-", episodes_per_batch=args.episodes_per_batch)
    changed = {
        k: getattr(cfg, k)
        for k in [
            "max_n_frames",
            "off_policy_collected_frames_per_batch",
            "on_policy_collected_frames_per_batch",
            "off_policy_n_envs_per_worker",
            "on_policy_n_envs_per_worker",
            "off_policy_n_optimizer_steps",
            "exploration_anneal_frames",
            "evaluation_interval",
            "evaluation_episodes",
        ]
    }
    algo = {k: v for k, v in vars(algorithm_config(algorithm)).items() if isinstance(v, (int, float, str, bool, type(None)))}
    return {
        "frames": args.frames,
        "eval_episodes": args.eval_episodes,
        "torch_threads": args.threads,
        "experiment_changed": changed,
        "algorithm_defaults": algo,
        "versions": {"benchmarl": benchmarl.__version__, "torchrl": torchrl.__version__, "torch": torch.__version__},
    }


def git_commit():
    out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    return out.stdout.strip() if out.returncode == 0 else None


def scene_env(experiment):
    """Our PettingZoo env under BenchMARL's test env (TransformedEnv > PettingZooWrapper)."""
    from qvec_arms import QvecParallelEnv

    env = experiment.test_env
    for _ in range(8):
        if isinstance(env, QvecParallelEnv):
            return env
        env = getattr(env, "base_env", None) or getattr(env, "_env", None)
        if env is None:
            break
    raise RuntimeError("cannot find the qvec_arms environment under BenchMARL's test env")


def train_and_evaluate(args, algorithm, preset, seed, name, settings):
    import torch
    from benchmarl.experiment import Experiment
    from benchmarl.models.mlp import MlpConfig
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    import qvec_arms
    from qvec_arms.benchmarl import QvecTask, experiment_config

    torch.set_num_threads(args.threads)
    scratch = Path(tempfile.mkdtemp(prefix=f"qvec-{name}-"))
    try:
        cfg = experiment_config(args.frames, str(scratch), episodes_per_batch=args.episodes_per_batch)
        task = QvecTask.POT_LIFT.get_task(config={"preset": preset})
        exp = Experiment(
            task=task,
            algorithm_config=algorithm_config(algorithm),
            model_config=MlpConfig.get_from_yaml(),
            critic_model_config=MlpConfig.get_from_yaml(),
            seed=seed,
            config=cfg,
        )
        cpu0, t0 = resource.getrusage(resource.RUSAGE_SELF), time.time()
        exp.run()
        train_wall = time.time() - t0
        cpu1 = resource.getrusage(resource.RUSAGE_SELF)
        train_cpu = (cpu1.ru_utime - cpu0.ru_utime) + (cpu1.ru_stime - cpu0.ru_stime)
        if exp.total_frames != args.frames:
            raise RuntimeError(f"{name}: BenchMARL trained {exp.total_frames} frames, expected {args.frames}")

        # Greedy, on episodes 0.. of the run seed, recorded as our evaluations are.
        env = scene_env(exp)
        env.reset(seed=seed)
        env.set_next_episode(0)
        bag = ROOT / args.bags / f"{name}-eval.mcap"
        env.record(bag, f"{name}-eval", {
            "algorithm": algorithm, "scene_preset": preset, "costs": ",".join(str(c) for c in env.spec_dict["costs"]),
            "seed": seed, "frames": args.frames, "eval_of": name, "agents": len(env.possible_agents),
            "benchmarl_version": settings["versions"]["benchmarl"], "git_commit": git_commit() or "",
        })
        t1 = time.time()
        per_episode_returns = []
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            for _ in range(args.eval_episodes):
                td = exp.test_env.rollout(max_steps=EPISODE_STEPS, policy=exp.policy, break_when_any_done=True)
                rewards = td.get(("next", "agent", "reward"))  # [steps, agents, 1]
                per_episode_returns.append([float(x) for x in rewards.sum(0).flatten()])
        env.finish_recording()
        eval_wall = time.time() - t1
        report = qvec_arms.classify(bag)
        # Which rule's prediction for this case the peer's greedy episodes meet (our classifier's
        # success rule of each cell).
        meets = [op for op in RULES if qvec_arms.classify(bag, expect=f"{preset}-{op}")["pass"]]
        if report["episodes"] != args.eval_episodes:
            raise RuntimeError(f"{name}: the bag holds {report['episodes']} episodes, expected {args.eval_episodes}")
        return dict(
            report,
            name=name,
            algorithm=algorithm,
            preset=preset,
            seed=seed,
            train_wall_s=round(train_wall, 1),
            train_cpu_s=round(train_cpu, 1),
            eval_wall_s=round(eval_wall, 1),
            episode_returns=per_episode_returns,
            meets=meets,
            source=str(bag.relative_to(ROOT)) if bag.is_relative_to(ROOT) else str(bag),
            settings=settings,
            settings_digest=digest(settings),
            git_commit=git_commit(),
            made_at=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        )
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def digest(settings):
    return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:16]


def load_results(folder):
    out = {}
    for p in sorted(Path(folder).glob("*.json")):
        r = json.loads(p.read_text())
        out[r["name"]] = r
    return out


def mean(xs):
    return sum(xs) / len(xs) if xs else float("nan")


def fmt_returns(rs):
    return "(" + ", ".join(f"{x:.1f}" for x in rs) + ")" if rs else "-"


def golden_fingerprint():
    for line in (ROOT / "docs/results/fingerprint.txt").read_text().splitlines():
        if line.startswith("fingerprint "):
            return line.split()[1]
    return None


def ours(preset):
    """Our cells of a case, from the reproduction's results (docs/results/runs)."""
    rows = {}
    for p in sorted((ROOT / "docs/results/runs").glob(f"repro-{preset}-*.json")):
        r = json.loads(p.read_text())
        cell = r.get("cell", "")
        op = cell.split("-", 1)[1] if "-" in cell else ""
        if op in OUR_CELLS:
            rows.setdefault(op, []).append(r)
    return rows


def behaviours(runs):
    counts = {}
    for r in runs:
        counts[r["label"]] = counts.get(r["label"], 0) + 1
    return ", ".join(f"{k} {v}/{len(runs)}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1]))


def write_page(args, results):
    from qvec_arms.benchmarl import experiment_config

    cfg = experiment_config(args.frames, "-", episodes_per_batch=args.episodes_per_batch)
    lines = [
        "# Standard MARL algorithms on our scene (BenchMARL)",
        "",
        "Written by `launch_scripts/peers.sh` (launch_scripts/peers.py) from docs/peers/runs/*.json and",
        "docs/results/runs/*.json; never by hand. Rerun it to regenerate; `--report-only` rewrites the page",
        "from the results alone.",
        "",
        "Each peer run trains one of BenchMARL's algorithms on the two-arm pot lift (`qvec_arms.benchmarl.",
        "QvecTask.POT_LIFT`) at our runs' budget: 150 episodes of 100 steps (15,000 frames), one seed, on the",
        "CPU with one torch thread. Its greedy policy then plays episodes 0-4 of its seed (the reset noise our",
        "evaluations face), recorded into our MCAP layout (bags/peers-*-eval.mcap) and classified by the",
        "reproduction's behaviour classes (`qvec_arms.classify`, the code `qvec classify` runs).",
        "",
        "Hyper-parameters: BenchMARL's defaults (its algorithm and MLP model YAMLs), with these changes,",
        "all forced by the budget (`qvec_arms.benchmarl.experiment_config`):",
        f"- batches of {args.episodes_per_batch} episodes ({args.episodes_per_batch * EPISODE_STEPS} frames) from one environment, not 6,000 frames",
        "  from 10: the default batch would be 40 % of the whole budget;",
        f"- {cfg.off_policy_n_optimizer_steps} updates per batch, the defaults' ratio (1,000 per 6,000 frames);",
        f"- exploration annealed over the {args.frames} frames (the default anneals over a budget of millions);",
        "- one evaluation at the end, CSV logs only.",
        "",
    ]
    golden = golden_fingerprint()
    want = [(a, p, s) for a in args.algorithms for p in args.presets for s in args.seeds]
    done = [n for n in (run_name(a, p, s, args.frames) for a, p, s in want) if n in results]
    lines += [f"**{len(done)} of {len(want)} runs are done** ({', '.join(args.algorithms)} x {', '.join(args.presets)} x seeds "
              f"{args.seeds[0]}-{args.seeds[-1]}); a missing run shows as `-`.", ""]
    for preset in args.presets:
        ours_rows = ours(preset)
        lines += [f"## {preset}", "", "| who | runs | behaviour (eval majority per seed) | mean returns (left, right) | train wall s (mean) |", "|---|---|---|---|---|"]
        for op in OUR_CELLS:
            rs = ours_rows.get(op, [])
            if rs:
                ret = [mean([r["returns"][i] for r in rs]) for i in range(2)]
                old = sum(r.get("fingerprint") != golden for r in rs)
                runs = f"{len(rs)} ({old} outdated †)" if old else f"{len(rs)}"
                lines.append(f"| ours: {op} | {runs} | {behaviours(rs)} | {fmt_returns(ret)} | {mean([r['train_wall_s'] for r in rs]):.0f} |")
        for a in args.algorithms:
            rs = [results[n] for n in (run_name(a, preset, s, args.frames) for s in args.seeds) if n in results]
            if rs:
                ret = [mean([r["returns"][i] for r in rs]) for i in range(2)]
                lines.append(f"| BenchMARL {a} | {len(rs)} | {behaviours(rs)} | {fmt_returns(ret)} | {mean([r['train_wall_s'] for r in rs]):.0f} |")
            else:
                lines.append(f"| BenchMARL {a} | 0 | - | - | - |")
        lines += ["", "Per seed (peers):", "", "| run | behaviour | share | returns (left, right) | train wall s | train CPU s |", "|---|---|---|---|---|---|"]
        for a in args.algorithms:
            for s in args.seeds:
                n = run_name(a, preset, s, args.frames)
                r = results.get(n)
                if r:
                    lines.append(f"| {n} | {r['label']} | {r['share']} | {fmt_returns(r['returns'])} | {r['train_wall_s']:.0f} | {r['train_cpu_s']:.0f} |")
                else:
                    lines.append(f"| {n} | - | - | - | - | - |")
        lines.append("")
    lines += [
        "Ours: the reproduction's results (docs/results.md); † marks results made by other numerics than",
        "the code's (`qvec reproduce` reruns them). Their wall time is two agent processes and the sim over",
        "DDS, sharing 2 cores; a peer's is one process on one core.",
        "",
        "## Reading it against the paper",
        "",
        "Each rule's cell predicts a behaviour for its case (docs/results.md: max, nash, maximin). For every",
        "peer and seed, the classifier checks its greedy episodes against each prediction, as it checks our",
        "runs (`qvec classify BAG --expect CELL`): the table counts the seeds that meet each one, so it says",
        "which rule's equilibrium the peer reaches, and at what cost.",
        "",
        "| case | who | seeds | " + " | ".join(f"meets {op}'s prediction" for op in RULES) + " | train wall s (mean) |",
        "|---|---|---|" + "---|" * len(RULES) + "---|",
    ]
    for preset in args.presets:
        ours_rows = ours(preset)
        for op in RULES:
            rs = ours_rows.get(op, [])
            if rs:
                lines.append(f"| {preset} | ours: {op} | {len(rs)} | " + " | ".join(
                    (f"{sum(r['pass'] for r in rs)}/{len(rs)}" if o == op else "") for o in RULES) + f" | {mean([r['train_wall_s'] for r in rs]):.0f} |")
        for a in args.algorithms:
            rs = [results[n] for n in (run_name(a, preset, s, args.frames) for s in args.seeds) if n in results]
            if rs:
                lines.append(f"| {preset} | BenchMARL {a} | {len(rs)} | " + " | ".join(
                    f"{sum(op in r['meets'] for r in rs)}/{len(rs)}" for op in RULES) + f" | {mean([r['train_wall_s'] for r in rs]):.0f} |")
    lines += ["", "In words (from the table above):", ""]
    for preset in args.presets:
        ours_rows = ours(preset)
        for a in args.algorithms:
            rs = [results[n] for n in (run_name(a, preset, s, args.frames) for s in args.seeds) if n in results]
            if not rs:
                continue
            met = {op: sum(op in r["meets"] for r in rs) for op in RULES}
            best = max(RULES, key=lambda op: met[op])
            wall = mean([r["train_wall_s"] for r in rs])
            if met[best] * 2 <= len(rs):
                lines.append(f"- {preset}, {a}: meets no rule's prediction in most seeds ({behaviours(rs)}); {wall:.0f} s of training a seed.")
                continue
            mine = ours_rows.get(best, [])
            cost = (f"{wall:.0f} s of training a seed, against {mean([r['train_wall_s'] for r in mine]):.0f} s for our {best} cell"
                    if mine else f"{wall:.0f} s of training a seed")
            lines.append(f"- {preset}, {a}: the outcome that {best} predicts in {met[best]}/{len(rs)} seeds ({behaviours(rs)}); {cost}.")
    lines += [
        "",
        "## Commands",
        "",
        "```sh",
        "launch_scripts/peers.sh                  # every run not yet in docs/peers/runs, then this page",
        f"launch_scripts/peers.sh --algorithms {','.join(args.algorithms)} --presets {','.join(args.presets)} --seeds {args.seeds[0]}-{args.seeds[-1]}",
        "launch_scripts/peers.sh --report-only    # this page from the results there",
        "```",
        "",
    ]
    out = ROOT / args.page
    out.write_text("\n".join(lines))
    print(f"peers: wrote {out} ({len(done)} of {len(want)} runs)", file=sys.stderr)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--algorithms", type=names_of(ALGORITHMS), default=["iql", "vdn", "qmix"])
    ap.add_argument("--presets", type=names_of(PRESETS), default=PRESETS)
    ap.add_argument("--seeds", type=seeds_of, default=list(range(6)), help="A-B or a comma list (default 0-5)")
    ap.add_argument("--frames", type=int, default=150 * EPISODE_STEPS, help="training frames (default 15000: 150 episodes of 100 steps)")
    ap.add_argument("--episodes-per-batch", type=int, default=10)
    ap.add_argument("--eval-episodes", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    ap.add_argument("--results", default="docs/peers/runs")
    ap.add_argument("--bags", default="bags")
    ap.add_argument("--page", default="docs/peers.md")
    ap.add_argument("--report-only", action="store_true")
    args = ap.parse_args()
    if args.frames < EPISODE_STEPS or args.frames % (args.episodes_per_batch * EPISODE_STEPS):
        ap.error(f"--frames {args.frames}: expected a multiple of one batch ({args.episodes_per_batch * EPISODE_STEPS} frames)")
    folder = ROOT / args.results
    folder.mkdir(parents=True, exist_ok=True)
    results = load_results(folder)
    if not args.report_only:
        # Seed by seed, so that a partial run (resumed later) covers every algorithm and case.
        plan = [(a, p, s) for s in args.seeds for p in args.presets for a in args.algorithms]
        todo = []
        for a, p, s in plan:
            n = run_name(a, p, s, args.frames)
            r = results.get(n)
            settings = settings_of(args, a)
            if r is None or r.get("settings_digest") != digest(settings):
                todo.append((a, p, s, n, settings))
        print(f"peers: {len(plan)} runs, {len(plan) - len(todo)} done, {len(todo)} to run", file=sys.stderr)
        for i, (a, p, s, n, settings) in enumerate(todo, 1):
            print(f"peers: [{i}/{len(todo)}] {n}", file=sys.stderr)
            r = train_and_evaluate(args, a, p, s, n, settings)
            (folder / f"{n}.json").write_text(json.dumps(r, indent=1) + "\n")
            results[n] = r
            print(f"peers: {n}: {r['label']} {r['share']}, returns {fmt_returns(r['returns'])}, "
                  f"train {r['train_wall_s']:.0f} s wall, {r['train_cpu_s']:.0f} s CPU", file=sys.stderr)
    write_page(args, results)


if __name__ == "__main__":
    main()
