"""PettingZoo's own checks on every scene and game: the parallel API test, the seed test, and
the render test where there is a scene to draw."""

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test, render_test
from pettingzoo.utils import parallel_to_aec

import qvec_arms
from qvec_arms import matrix_game_env, pot_lift_env

GAME_FILE = """
name = "three_player_coordination"
actions = [2, 2, 3]
payoffs = [
  [1, 1, 1], [0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0],
  [0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0], [2, 2, 2],
]
horizon = 7
"""

SCENES = [dict(preset=p) for p in qvec_arms.preset_names()] + [dict(arms=4), dict(preset="case1", costs="-1,-2")]


def scene_id(kw):
    return ",".join(f"{k}={v}" for k, v in kw.items())


@pytest.mark.parametrize("kw", SCENES, ids=scene_id)
def test_scene_passes_the_parallel_api_and_seed_tests(kw):
    env = pot_lift_env(**kw)
    parallel_api_test(env, num_cycles=150)
    parallel_seed_test(lambda: pot_lift_env(**kw), num_cycles=60)


@pytest.mark.parametrize("game", qvec_arms.game_names())
def test_game_passes_the_parallel_api_and_seed_tests(game):
    parallel_api_test(matrix_game_env(game), num_cycles=50)
    parallel_seed_test(lambda: matrix_game_env(game), num_cycles=50)


def test_a_game_file_of_three_players(tmp_path):
    f = tmp_path / "g.toml"
    f.write_text(GAME_FILE)
    env = matrix_game_env(game_file=str(f))
    assert env.possible_agents == ["agent_0", "agent_1", "agent_2"]
    assert [env.action_space(a).n for a in env.possible_agents] == [2, 2, 3]
    parallel_api_test(env, num_cycles=20)
    parallel_seed_test(lambda: matrix_game_env(game_file=str(f)), num_cycles=20)
    env.reset(seed=0)
    _, rewards, _, trunc, _ = env.step({"agent_0": 1, "agent_1": 1, "agent_2": 2})
    assert rewards == {"agent_0": 2.0, "agent_1": 2.0, "agent_2": 2.0} and not any(trunc.values())


@pytest.mark.parametrize("kw", [dict(preset="case1"), dict(preset="tri_case1")], ids=scene_id)
def test_scene_passes_the_render_test(kw):
    # The scenes draw offscreen (rgb_array); "human" (a window) is not offered, so the test's
    # first call, which only reads the metadata, gets no render mode.
    def env_fn(render_mode=None):
        return parallel_to_aec(pot_lift_env(render_mode=None if render_mode == "human" else render_mode, width=64, height=48, **kw))

    render_test(env_fn)


def test_the_horizon_is_a_truncation_and_the_infos_carry_the_diagnostics():
    env = pot_lift_env(preset="case2")
    obs, infos = env.reset(seed=3)
    assert obs["agent_0"].dtype == np.float32 and obs["agent_0"].shape == (12,)
    assert {"pot_height", "tilt_deg", "left_grasp", "right_grasp", "reward_height"} <= set(infos["agent_0"])
    keys = set(infos["agent_0"])
    steps = 0
    while env.agents:
        obs, rewards, term, trunc, infos = env.step({a: 2 for a in env.agents})
        steps += 1
        assert not any(term.values())
        terms = [infos["agent_1"][f"reward_{k}"] for k in ("height", "angle", "gripper", "action")]
        assert np.float32(sum(np.float32(v) for v in terms)) == pytest.approx(rewards["agent_1"], abs=1e-4)
        assert all(isinstance(v, (int, float)) for info in infos.values() for v in info.values())
        assert all(set(info) == keys for info in infos.values())
    assert steps == 100 and all(trunc.values())
    assert env.state_space.contains(env.state()) and np.array_equal(env.state(), obs["agent_0"])
    assert infos["agent_0"]["pot_height"] > 0.05  # both arms lifted


def test_bad_input_is_a_clear_error():
    with pytest.raises(ValueError, match="case3"):
        pot_lift_env(preset="case3")
    with pytest.raises(ValueError, match="write --preset case2"):
        pot_lift_env(costs="case2")
    with pytest.raises(ValueError, match="3 values; expected 2"):
        pot_lift_env(costs="0,-5,-5")
    env = pot_lift_env()
    with pytest.raises(ValueError, match="reset"):
        env.step({"agent_0": 0, "agent_1": 0})
    env.reset(seed=0)
    with pytest.raises(ValueError, match="no action for agent_1"):
        env.step({"agent_0": 0})
    with pytest.raises(ValueError, match=r"action 4 of agent_0: expected an integer in 0\.\.4"):
        env.step({"agent_0": 4, "agent_1": 0})
    with pytest.raises(ValueError, match="render_mode 'human'"):
        pot_lift_env(render_mode="human")
    with pytest.raises(ValueError, match="unknown game preset"):
        matrix_game_env("chess")
