"""BenchMARL's algorithms train on the scenes through qvec_arms.benchmarl (where BenchMARL is
installed: launch_scripts/setup_python.sh --peers)."""

import json
from pathlib import Path

import pytest

REASON = "BenchMARL is not installed (launch_scripts/setup_python.sh --peers installs it)"


@pytest.mark.parametrize("algorithm,task_config", [("qmix", {"preset": "case1"}), ("iql", {"game": "table1"})])
def test_an_algorithm_trains_and_evaluates_on_a_scene(tmp_path, algorithm, task_config):
    pytest.importorskip("benchmarl", reason=REASON)
    from benchmarl.algorithms import IqlConfig, QmixConfig
    from benchmarl.experiment import Experiment
    from benchmarl.models.mlp import MlpConfig

    from qvec_arms.benchmarl import QvecTask, experiment_config

    task = (QvecTask.POT_LIFT if "preset" in task_config else QvecTask.MATRIX_GAME).get_task(config=task_config)
    horizon = 100 if "preset" in task_config else 10
    cfg = experiment_config(frames=2 * horizon, save_folder=str(tmp_path), episodes_per_batch=2, optimizer_steps=5)
    cfg.off_policy_collected_frames_per_batch = 2 * horizon
    cfg.evaluation_interval = 2 * horizon
    cfg.create_json = True
    algo = {"qmix": QmixConfig, "iql": IqlConfig}[algorithm].get_from_yaml()
    exp = Experiment(task=task, algorithm_config=algo, model_config=MlpConfig.get_from_yaml(),
                     critic_model_config=MlpConfig.get_from_yaml(), seed=0, config=cfg)
    exp.run()
    assert exp.total_frames == 2 * horizon
    results = [json.loads(p.read_text()) for p in Path(tmp_path).rglob("*.json")]
    assert results, f"no BenchMARL result JSON under {tmp_path}"


def test_the_peers_runner_trains_records_classifies_and_writes_its_page(tmp_path):
    """launch_scripts/peers.py end to end at a tiny budget: a result with its behaviour and the
    predictions it meets, its evaluation bag in our layout, the page; a second call resumes."""
    pytest.importorskip("benchmarl", reason=REASON)
    import subprocess
    import sys

    import qvec_arms

    script = Path(__file__).resolve().parents[3] / "launch_scripts" / "peers.py"
    cmd = [sys.executable, str(script), "--algorithms", "iql", "--presets", "case2", "--seeds", "1-1", "--frames", "200",
           "--episodes-per-batch", "2", "--eval-episodes", "2", "--results", str(tmp_path / "runs"), "--bags", str(tmp_path / "bags"),
           "--page", str(tmp_path / "peers.md")]
    out = subprocess.run(cmd, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-3000:]
    r = json.loads((tmp_path / "runs" / "peers-iql-case2-s1-f200.json").read_text())
    assert r["episodes"] == 2 and len(r["episode_returns"]) == 2 and set(r["meets"]) <= {"max", "nash", "maximin"}
    bag = tmp_path / "bags" / "peers-iql-case2-s1-f200-eval.mcap"
    assert qvec_arms.classify(bag)["per_episode"] == r["per_episode"]
    assert "BenchMARL iql" in (tmp_path / "peers.md").read_text()
    again = subprocess.run(cmd, capture_output=True, text=True)
    assert again.returncode == 0 and "1 done, 0 to run" in again.stderr, again.stderr[-3000:]
    bad = subprocess.run(cmd[:2] + ["--algorithms", "dqn"], capture_output=True, text=True)
    assert bad.returncode == 2 and "expected a comma list of iql, vdn, qmix, mappo" in bad.stderr
