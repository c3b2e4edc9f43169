"""Python gives the Rust crates' numbers bit for bit, on cases tests/python.rs writes from them
(QVEC_PY_CASES): the operators on random games of 2-4 agents, and the scenes' rollouts (fixed
joint actions on every preset, and committed evaluation bags re-simulated).

Run through `cargo test --test python`, which writes the cases; run alone, these tests skip."""

import json
import os
from pathlib import Path

import numpy as np
import pytest

from qvec_arms import classify, operators, pot_lift_env

CASES = os.environ.get("QVEC_PY_CASES")
needs_cases = pytest.mark.skipif(CASES is None, reason="the cases come from the Rust crates: cargo test --test python")


def load(name):
    return json.loads(Path(CASES, name).read_text())


def f32(bits):
    return np.array(bits, dtype=np.uint32).view(np.float32)


def f32_bits(values):
    return np.asarray(values, dtype=np.float32).view(np.uint32).tolist()


@needs_cases
def test_the_operators_equal_the_rust_core_on_random_games():
    cases = load("operators.json")
    assert len(cases) >= 1000
    agents = {2: 0, 3: 0, 4: 0}
    compared = 0
    for i, c in enumerate(cases):
        sizes = tuple(c["sizes"])
        n = len(sizes)
        agents[n] += 1
        q = f32(c["q_bits"]).reshape((n,) + sizes)  # (n, k_1, ..., k_n)
        flat = q.reshape(n, -1)  # (n, |A|), with sizes=
        for op, want in c["choices"].items():
            where = f"case {i} (sizes {sizes}), {op}"
            for qq, sz in ((q, None), (flat, sizes), (q.astype(np.float64), None)):
                got = operators.select(op, qq, c["key"], sizes=sz, tolerance=c["tolerance"], leader=c["leader"], sample_key=c["sample_key"])
                assert (got.joint, got.kind, got.candidates) == (want["joint"], want["kind"], want["candidates"]), where
                assert got.actions == tuple(int(x) for x in np.unravel_index(want["joint"], sizes)), where
            if "sigma_bits" in want:
                sigma, tied = operators.strategy(op, q, c["key"])
                assert sigma.shape == sizes, where
                assert sigma.reshape(-1).view(np.uint64).tolist() == want["sigma_bits"] and tied == want["tied"], where
            else:
                assert operators.strategy(op, q, c["key"]) is None, where
                got = operators.choices(op, q, tolerance=c["tolerance"])
                assert got == [tuple(int(x) for x in np.unravel_index(j, sizes)) for j in want["choices"]], where
            compared += 1
        named = getattr(operators, "nash")(q, c["key"], tolerance=c["tolerance"], leader=c["leader"])
        assert named.joint == c["choices"]["nash"]["joint"]
    assert all(v > 100 for v in agents.values()), agents
    assert compared > 6000


@needs_cases
def test_the_operators_take_torch_tensors():
    torch = pytest.importorskip("torch", reason="torch is not installed (launch_scripts/setup_python.sh --peers installs it)")
    for c in load("operators.json")[:300]:
        sizes = tuple(c["sizes"])
        q = f32(c["q_bits"]).reshape((len(sizes),) + sizes)
        for op, want in c["choices"].items():
            got = operators.select(op, torch.from_numpy(q.copy()), c["key"], tolerance=c["tolerance"], leader=c["leader"], sample_key=c["sample_key"])
            assert (got.joint, got.kind, got.candidates) == (want["joint"], want["kind"], want["candidates"]), f"{sizes} {op}"
        flat = torch.from_numpy(q.reshape(len(sizes), -1).copy()).requires_grad_(True)
        assert operators.max(flat, c["key"], sizes=sizes).joint == c["choices"]["max"]["joint"]


def test_keys_are_the_agents_keys():
    # DrawKey::acting, ::training, ::per_run (qvec_core::draw), as the agents make them.
    assert operators.acting_key(5, 2, 9) == (5, 2, 9, 0)
    assert operators.training_key(5, 3, 4) == (5, 3, 2**64 - 1, 4)
    assert operators.acting_key(5, 2, 9, "per_run") == (5, 2**64 - 1, 2**64 - 2, 0)
    assert operators.leader(5, 2) in (0, 1) and operators.leader(5, 2, "per_step") is None


def test_bad_tables_are_a_clear_error():
    with pytest.raises(ValueError, match=r"expected \(n, k_1, ..., k_n\)"):
        operators.max(np.zeros((3, 2, 2)), (0, 0, 0, 0))
    with pytest.raises(ValueError, match="not finite"):
        operators.nash(np.full((2, 2, 2), np.nan), (0, 0, 0, 0))
    with pytest.raises(ValueError, match="at most 2 agents"):
        operators.nash_mixed(np.zeros((3, 2, 2, 2)), (0, 0, 0, 0))
    with pytest.raises(ValueError, match="unknown operator"):
        operators.select("best", np.zeros((2, 2, 2)), (0, 0, 0, 0))
    with pytest.raises(ValueError, match=r"key \(0, 0\)"):
        operators.max(np.zeros((2, 2, 2)), (0, 0))


@needs_cases
def test_rollouts_equal_the_rust_scene_and_the_recorded_bags():
    rollouts = load("rollouts.json")
    names = [r["name"] for r in rollouts]
    assert sum("mcap" in n for n in names) >= 6 and "four arms" in names
    for r in rollouts:
        env = pot_lift_env(scene_toml=r["scene_toml"])
        obs, infos = env.reset(seed=r["seed"], options={"episode": r["episode"]})
        assert f32_bits(obs["agent_0"]) == r["reset_state_bits"], f"{r['name']}: the reset state"
        for t, s in enumerate(r["steps"], start=1):
            actions = {a: x for a, x in zip(env.agents, s["actions"])}
            obs, rewards, _, trunc, infos = env.step(actions)
            where = f"{r['name']}, step {t}"
            assert all(f32_bits(o) == s["state_bits"] for o in obs.values()), f"{where}: the state"
            assert f32_bits([rewards[a] for a in env.possible_agents]) == s["reward_bits"], f"{where}: the rewards"
            terms = [[infos[a][f"reward_{k}"] for k in env.spec_dict["reward_terms"]] for a in env.possible_agents]
            assert [f32_bits(t_) for t_ in terms] == s["reward_term_bits"], f"{where}: the reward terms"
            diag = [infos["agent_0"][k] for k in env.spec_dict["diagnostics"]]
            assert diag == s["diagnostics"], f"{where}: the diagnostics"
            assert all(v == s["truncated"] for v in trunc.values()), f"{where}: the truncation"


@needs_cases
def test_a_recorded_replay_of_a_committed_bag_classifies_as_it():
    """Each committed bag's episodes, replayed under their joint actions with recording on: the
    bag Python writes classifies as the committed bag's episodes did. tests/python.rs then
    compares its states with the committed bag's, bit for bit."""
    by_bag = {}
    for r in load("rollouts.json"):
        if "bag" in r:
            by_bag.setdefault(r["bag"], []).append(r)
    assert len(by_bag) >= 3
    for bag, rs in by_bag.items():
        env = pot_lift_env(scene_toml=rs[0]["scene_toml"])
        env.reset(seed=rs[0]["seed"])
        out = Path(CASES, f"recorded-{bag}")
        env.record(out, f"python-replay-{bag}", {"seed": rs[0]["seed"], "replayed_from": bag})
        for r in rs:
            env.reset(options={"episode": r["episode"]})
            for s in r["steps"]:
                env.step({a: x for a, x in zip(env.possible_agents, s["actions"])})
        assert env.finish_recording() > 0
        # The committed bag and its result, as tests/python.rs copied them from HEAD.
        mine, theirs = classify(out), classify(Path(CASES, bag))
        # The committed result's verdict against its cell's prediction, through the binding.
        result = json.loads(Path(CASES, bag.replace("-eval.mcap", ".json")).read_text())
        verdict = classify(Path(CASES, bag), expect=result["cell"])
        assert (verdict["expected"], verdict.get("pass")) == (result["expected"], result.get("pass")), bag
        episodes = [r["episode"] for r in rs]
        assert mine["per_episode"] == [theirs["per_episode"][e] for e in episodes], bag
        assert mine["returns"] != [] and mine["episodes"] == len(rs)
    with pytest.raises(ValueError, match="finish_recording: nothing is being recorded"):
        env.finish_recording()
