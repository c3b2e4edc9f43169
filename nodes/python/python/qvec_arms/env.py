"""The qvec-arms scenes as PettingZoo ``ParallelEnv``s.

Both wrap one ``qvec_arms._native.Env``: the Rust environment the runs step (the MuJoCo pot lift
of ``qvec_scene``, or a matrix game of ``qvec_core::games``), so states and rewards are the runs'
own, bit for bit.

- Agents are ``agent_0 .. agent_{n-1}`` (the node names of a run); arm i of the scene is agent i.
- Every agent observes the whole state (the arms' joint angles; a matrix game's bias and time
  fraction), float32, as each agent's network does.
- Rewards are each arm's eq. 1 reward, as the sim publishes it.
- The horizon is a truncation, never a termination (none of the scenes has a terminal state).
- ``reset(seed=s)`` gives run seed s's episode 0; each later ``reset()`` the next episode of the
  same seed, so a sequence of resets reproduces the reset noise of a run's episodes.
  ``options={"episode": e}`` starts episode e of the current seed; ``set_next_episode(e)`` makes
  the next plain ``reset()`` start episode e (for wrappers that pass no options, as TorchRL's).
- ``infos[agent]`` holds the diagnostics (pot height, tilt, per-arm grasp, travel, ...), the
  agent's reward terms of the step (``reward_height``, ``reward_angle``, ...; 0 at the reset),
  the episode and the step: flat numbers, the same keys at every step.
- ``render_mode="rgb_array"``: MuJoCo's offscreen renderer (EGL; no display needed).
- ``record(path, run_id, metadata)`` writes every later reset and step into an MCAP bag of the
  runs' evaluation layout (``qvec classify``, ``bag summary``, ``qvec resim`` and Foxglove read
  it as one of ours); ``finish_recording()`` closes it.
"""

import functools

import gymnasium
import numpy as np
from gymnasium.spaces import Box, Discrete
from pettingzoo import ParallelEnv

from . import _native


class QvecParallelEnv(ParallelEnv):
    metadata = {"render_modes": ["rgb_array"], "name": "qvec_arms", "is_parallelizable": True, "render_fps": 4}

    def __init__(self, native, render_mode=None, camera="front", width=480, height=360):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode {render_mode!r}: expected None or 'rgb_array'")
        self._native = native
        self._spec = native.spec()
        self.metadata = dict(self.metadata, name=f"qvec_arms_{self._spec['name']}")
        n = len(self._spec["action_sizes"])
        self.possible_agents = [f"agent_{i}" for i in range(n)]
        self.agents = []
        self.render_mode = render_mode
        self._camera, self._width, self._height = camera, width, height
        self._spaces_obs = {
            a: Box(low=-np.inf, high=np.inf, shape=(self._spec["state_dim"],), dtype=np.float32) for a in self.possible_agents
        }
        self._spaces_act = {a: Discrete(k) for a, k in zip(self.possible_agents, self._spec["action_sizes"])}
        # The global state (PettingZoo's state(), a centralised critic's or mixer's input): the
        # same joint state every agent observes.
        self.state_space = Box(low=-np.inf, high=np.inf, shape=(self._spec["state_dim"],), dtype=np.float32)
        self._seed = 0
        self._episode = None
        self._step = 0
        self._state = None

    @property
    def spec_dict(self):
        """The Rust environment's description (qvec_core::EnvSpec, with the scene's costs)."""
        return dict(self._spec)

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent):
        return self._spaces_obs[agent]

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent):
        return self._spaces_act[agent]

    def state(self):
        return np.array(self._state, dtype=np.float32)

    def _infos(self, diagnostics, reward_terms):
        names = self._spec["diagnostics"]
        base = {"episode": self._episode, "step": self._step}
        base.update(zip(names, (float(v) for v in diagnostics)))
        infos = {}
        for i, a in enumerate(self.possible_agents):
            info = dict(base)
            # Flat numbers with the same keys at the reset (no reward yet: 0) and at every step, as
            # TorchRL's and RLlib's wrappers turn infos into arrays of a fixed spec.
            terms = reward_terms[i] if reward_terms is not None else [0.0] * len(self._spec["reward_terms"])
            info.update((f"reward_{k}", float(v)) for k, v in zip(self._spec["reward_terms"], terms))
            infos[a] = info
        return infos

    def _observations(self):
        return {a: np.array(self._state, dtype=np.float32) for a in self.agents}

    def reset(self, seed=None, options=None):
        if seed is not None:
            if not isinstance(seed, (int, np.integer)) or seed < 0:
                raise ValueError(f"seed {seed!r}: expected an integer >= 0 (a run seed)")
            self._seed = int(seed)
            self._native.set_seed(self._seed)
            self._episode = 0
        else:
            self._episode = 0 if self._episode is None else self._episode + 1
        if options and "episode" in options:
            e = options["episode"]
            if not isinstance(e, (int, np.integer)) or e < 0:
                raise ValueError(f"options['episode'] {e!r}: expected an integer >= 0")
            self._episode = int(e)
        self._state = self._native.reset(self._episode)
        self._step = 0
        self.agents = list(self.possible_agents)
        return self._observations(), self._infos(self._native.diagnostics(), None)

    def set_next_episode(self, episode):
        """The next ``reset()`` without a seed or options starts ``episode`` (then e+1, ...)."""
        if not isinstance(episode, (int, np.integer)) or episode < 0:
            raise ValueError(f"set_next_episode({episode!r}): expected an integer >= 0")
        self._episode = int(episode) - 1

    def step(self, actions):
        if not self.agents:
            raise ValueError("step: the episode has ended (or never started); call reset() first")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"step: no action for {', '.join(missing)}; expected one per agent of {self.agents}")
        joint = []
        for a in self.agents:
            v = actions[a]
            if isinstance(v, np.ndarray):
                v = v.item()
            if not isinstance(v, (int, np.integer)) or not self._spaces_act[a].contains(np.int64(v)):
                raise ValueError(f"step: action {actions[a]!r} of {a}: expected an integer in 0..{self._spaces_act[a].n}")
            joint.append(int(v))
        r = self._native.step(joint)
        self._step += 1
        self._state = r["state"]
        rewards = {a: float(x) for a, x in zip(self.agents, r["rewards"])}
        terminations = {a: bool(r["terminal"]) for a in self.agents}
        truncations = {a: bool(r["truncated"]) for a in self.agents}
        observations = self._observations()
        infos = self._infos(r["diagnostics"], r["reward_terms"])
        if r["terminal"] or r["truncated"]:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn("render() without a render_mode: make the environment with render_mode='rgb_array'")
            return None
        if "arms" not in self._spec:
            raise ValueError("render: a matrix game has no scene to draw")
        raw = self._native.render(self._camera, self._width, self._height)
        return np.frombuffer(raw, dtype=np.uint8).reshape(self._height, self._width, 3)

    def record(self, path, run_id, metadata=None):
        """Record every later reset and step into the MCAP bag ``path`` (replaced) with run id
        ``run_id``: the sim's SimStates (and for the scene its robot topics) as a run's
        evaluation bag holds them. ``metadata`` (str to str) goes into the bag's run metadata:
        give the scene (``scene_preset``, ``costs``), the ``seed`` and who acted."""
        meta = {str(k): str(v) for k, v in (metadata or {}).items()}
        self._native.record(str(path), str(run_id), meta)

    def finish_recording(self):
        """Close the bag of :meth:`record`; returns the number of messages in it."""
        return self._native.finish_recording()

    def close(self):
        pass


def pot_lift_env(preset=None, arms=None, costs=None, scene_toml=None, render_mode=None, camera="front", width=480, height=360):
    """The MuJoCo pot lift. ``preset``: case1, case2, table3 (two arms), tri_case1, tri_case2,
    tri_asym (three); or ``arms`` (2-4) for case 1's scene of that many arms; ``costs``
    "c1,...,cn" over the scene's; ``scene_toml`` a whole scene (``qvec scene-config`` prints one).
    """
    native = _native.Env.pot_lift(preset=preset, arms=arms, costs=costs, scene_toml=scene_toml)
    return QvecParallelEnv(native, render_mode=render_mode, camera=camera, width=width, height=height)


def matrix_game_env(game="table1", game_file=None, costs=None, horizon=None):
    """A repeated matrix game: a preset (table1, table2, table3, pd, pennies; the paper's Tables
    I-III) or a game file (TOML, any number of players); ``costs`` (c1, c2) for the paper's
    tables; ``horizon`` steps per episode (default the game's)."""
    text = None
    if game_file is not None:
        with open(game_file, encoding="utf-8") as f:
            text = f.read()
    if costs is not None:
        costs = tuple(float(c) for c in costs)
        if len(costs) != 2:
            raise ValueError(f"costs {costs!r}: expected (c1, c2)")
    native = _native.Env.matrix_game(game=game, game_toml=text, costs=costs, horizon=horizon)
    return QvecParallelEnv(native)
