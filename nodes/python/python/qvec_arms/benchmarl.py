"""The qvec-arms scenes as BenchMARL tasks, so that BenchMARL's algorithms (IQL, VDN, QMIX,
MAPPO, ...) train on them as on its own environments.

Needs BenchMARL (``launch_scripts/setup_python.sh --peers``)::

    from qvec_arms.benchmarl import QvecTask, experiment_config
    from benchmarl.algorithms import QmixConfig
    from benchmarl.experiment import Experiment
    from benchmarl.models.mlp import MlpConfig

    task = QvecTask.POT_LIFT.get_task(config={"preset": "case1"})
    Experiment(task=task, algorithm_config=QmixConfig.get_from_yaml(), model_config=MlpConfig.get_from_yaml(),
               critic_model_config=MlpConfig.get_from_yaml(), seed=0, config=experiment_config(15_000, "out")).run()

The environment is ``pot_lift_env`` (or ``matrix_game_env``) through TorchRL's
``PettingZooWrapper``: discrete (categorical) actions, every agent observing the joint state,
the joint state as the global ``state`` (QMIX's mixer input), one group ``agent`` of all arms.
"""

import copy
from typing import Callable, Dict, List, Optional

from benchmarl.environments.common import Task, TaskClass
from benchmarl.experiment import ExperimentConfig
from torchrl.data import Composite
from torchrl.envs import EnvBase, PettingZooWrapper

from .env import matrix_game_env, pot_lift_env


class QvecTaskClass(TaskClass):
    """A task's config: ``{"preset": ...}`` or ``{"arms": n, "costs": ...}`` for the pot lift,
    ``{"game": ...}`` (and ``"game_file"``, ``"costs"``, ``"horizon"``) for POT_LIFT's sibling
    MATRIX_GAME."""

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: Optional[int], device) -> Callable[[], EnvBase]:
        if continuous_actions:
            raise ValueError("the qvec-arms scenes have discrete actions only (prefer_continuous_actions is ignored)")
        config = copy.deepcopy(self.config)
        make = pot_lift_env if self.name == "POT_LIFT" else matrix_game_env
        return lambda: PettingZooWrapper(
            env=make(**config), categorical_actions=True, seed=seed, return_state=True, use_mask=False, device=device
        )

    def supports_continuous_actions(self) -> bool:
        return False

    def supports_discrete_actions(self) -> bool:
        return True

    def has_render(self, env: EnvBase) -> bool:
        return False

    def max_steps(self, env: EnvBase) -> int:
        return int(env._env.spec_dict["horizon"])

    def group_map(self, env: EnvBase) -> Dict[str, List[str]]:
        return env.group_map

    def state_spec(self, env: EnvBase) -> Optional[Composite]:
        return Composite({"state": env.observation_spec["state"].clone()})

    def action_mask_spec(self, env: EnvBase) -> Optional[Composite]:
        return None

    def _group_entry(self, env: EnvBase, keep: str) -> Composite:
        """The wrapper's observation spec with only each group's entry `keep`."""
        spec = env.observation_spec.clone()
        for group in self.group_map(env):
            for key in list(spec[group].keys()):
                if key != keep:
                    del spec[group][key]
        del spec["state"]
        return spec

    def observation_spec(self, env: EnvBase) -> Composite:
        return self._group_entry(env, "observation")

    def info_spec(self, env: EnvBase) -> Optional[Composite]:
        return self._group_entry(env, "info")

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec

    @staticmethod
    def env_name() -> str:
        return "qvec_arms"


class QvecTask(Task):
    """The tasks: the MuJoCo pot lift and the matrix games (their config says which scene)."""

    POT_LIFT = None
    MATRIX_GAME = None

    @staticmethod
    def associated_class():
        return QvecTaskClass


def experiment_config(frames: int, save_folder: str, episodes_per_batch: int = 10, optimizer_steps: Optional[int] = None) -> ExperimentConfig:
    """BenchMARL's default experiment config, on the CPU, with what a budget of ``frames``
    control steps needs: batches of ``episodes_per_batch`` episodes of 100 steps from one
    environment (the defaults' 6,000 frames from 10 would be the whole budget in under 3
    batches), ``optimizer_steps`` updates per batch (default: the defaults' ratio, 1,000 updates
    per 6,000 frames), exploration annealed over the whole budget (the default anneals over a
    budget of millions), one greedy evaluation of 5 episodes at the end, CSV logs only."""
    cfg = ExperimentConfig.get_from_yaml()
    frames_per_batch = episodes_per_batch * 100
    if optimizer_steps is None:
        optimizer_steps = round(cfg.off_policy_n_optimizer_steps * frames_per_batch / cfg.off_policy_collected_frames_per_batch)
    cfg.sampling_device = cfg.train_device = cfg.buffer_device = "cpu"
    cfg.max_n_frames = frames
    cfg.off_policy_collected_frames_per_batch = cfg.on_policy_collected_frames_per_batch = frames_per_batch
    cfg.off_policy_n_envs_per_worker = cfg.on_policy_n_envs_per_worker = 1
    cfg.off_policy_n_optimizer_steps = optimizer_steps
    cfg.exploration_anneal_frames = frames
    cfg.evaluation_interval = frames
    cfg.evaluation_episodes = 5
    cfg.render = False
    cfg.loggers = ["csv"]
    cfg.save_folder = save_folder
    return cfg
