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
