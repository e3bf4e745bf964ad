"""``black_death=True``: swarms that change size (``n_robots=(lo, hi)``) and robots that fail
(``failure_rate``) with every possible agent kept in ``agents`` and the rest masked, and the
wrappers that need a fixed set of agents: TorchRL's ``PettingZooWrapper(use_mask=True)``,
SuperSuit's vector env with SB3. RLlib's case is in ``tests_rllib/test_rllib.py``."""

import numpy as np
import pytest
import torch
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test
from torchrl.envs.libs.pettingzoo import PettingZooWrapper
from torchrl.envs.utils import check_env_specs

import swarm_env as se
from swarm_env.params import OptionTypeError

# 0.2 s episodes of 20 control periods; 600 failures a minute: about two per episode
CHANGING = {"n_robots": (3, 6), "failure_rate": 600.0, "episode_seconds": 0.2, "init_radius": 1.0}


def _step_both(kw, seed, episodes=3, policy_seed=0):
    """Step the env with and without ``black_death`` side by side on the same seed, the same
    actions for the robots that are agents without it, random ones (out of range too) for the
    masked ones. Yields ``(plain step, black-death step, plain agents before the step)``."""
    plain, bd = se.parallel_env(**kw), se.parallel_env(black_death=True, **kw)
    rng = np.random.default_rng(policy_seed)
    for e in range(episodes):
        op, ip = plain.reset(seed=seed if e == 0 else None)
        ob, ib = bd.reset(seed=seed if e == 0 else None)
        assert bd.agents == bd.possible_agents
        yield (op, None, None, None, ip), (ob, None, None, None, ib), list(plain.agents)
        while plain.agents:
            before = list(plain.agents)
            acts = {a: rng.uniform(-1.5, 1.5, 2) for a in bd.agents}
            acts.update({a: np.full(2, np.nan) for a in bd.agents if a not in before})  # ignored
            p = plain.step({a: acts[a] for a in before})
            b = bd.step(acts)
            yield p, b, before
        assert not bd.agents  # the episode ends for every agent at once


@pytest.mark.parametrize("kw", [CHANGING,
                                {**CHANGING, "action_level": "velocity", "policy_period": 0.05,
                                 "episode_seconds": 0.5},
                                {"scenario": "leader", "n_robots": (4, 6), "failure_rate": 600.0,
                                 "episode_seconds": 0.2, "init_radius": 1.0}],
                         ids=["torque", "velocity-held", "leader"])
def test_masked_robots_observe_zeros_earn_zero_and_the_others_are_bit_identical(kw):
    """Every possible agent is an agent all episode. A robot that is an agent without the
    option observes and earns bit for bit the same (a failing robot's last, real
    observation included); one that is not observes zeros, earns 0, is not terminated
    before the others, and its ``active`` info is 0. The episodes drew a size below the largest, and failed
    robots."""
    sizes, failures = set(), 0
    for p, b, before in _step_both(kw, seed=3):
        obs_p, rew_p, term_p, _, info_p = p
        obs_b, rew_b, term_b, trunc_b, info_b = b
        assert obs_b.keys() == info_b.keys() == set(se.parallel_env(**kw).possible_agents)
        if rew_p is None:  # a reset
            sizes.add(len(before))
        else:  # the episode ends for every agent at once: at the time limit, or when all failed
            assert len(set(term_b.values())) == len(set(trunc_b.values())) == 1
            assert any(term_b.values()) == (not any(trunc_b.values()) and not any(
                info_b[a]["active"] for a in info_b))
            failures += sum(term_p.values())
        for a in obs_b:
            if a in obs_p:
                assert np.array_equal(obs_b[a], obs_p[a]) and obs_b[a].dtype == obs_p[a].dtype, a
                assert rew_p is None or rew_b[a] == rew_p[a], a
                assert info_b[a]["active"] == (0.0 if term_p and term_p[a] else 1.0)
                assert {k: v for k, v in info_b[a].items() if k != "active"} == info_p[a]
            else:
                assert not obs_b[a].any() and info_b[a]["active"] == 0.0, a
                assert rew_p is None or rew_b[a] == 0.0, a
    assert min(sizes) < max(sizes) and failures >= 2, (sizes, failures)


def test_black_death_passes_pettingzoo_tests_and_refuses_non_bools():
    parallel_api_test(se.parallel_env(black_death=True, **CHANGING), num_cycles=60)
    api_test(se.env(black_death=True, **CHANGING), num_cycles=60)  # the AEC view
    parallel_seed_test(lambda: se.parallel_env(black_death=True, **CHANGING))
    for bad in (1, "yes", None):
        with pytest.raises(OptionTypeError, match=r"swarm_env.black_death = .* is not a bool"):
            se.parallel_env(black_death=bad)
    env = se.parallel_env(black_death=True, infos="full", n_robots=4)
    assert env.info_keys.index("active") < env.info_keys.index("swarm_time")  # the robot's own keys
    env.reset(seed=0)
    with pytest.raises(ValueError, match="missing agents"):  # a masked agent's action is still required
        env.step({a: np.zeros(2) for a in env.agents[1:]})


def test_torchrl_use_mask_rolls_out_changing_sizes_and_failures_with_specs():
    """Without the option TorchRL's wrapper raises ``KeyError: 'robot_5'`` at reset; with it,
    ``check_env_specs`` passes and a rollout over three episodes holds, for every robot, what
    the env stepped by hand (without the option) gives: the same observations and rewards for
    the agents, zeros for the rest, the mask in ``("robot", "info", "active")``."""
    with pytest.raises(KeyError):
        PettingZooWrapper(env=se.parallel_env(**CHANGING), use_mask=True, categorical_actions=False,
                          seed=0).rollout(5)
    env = PettingZooWrapper(env=se.parallel_env(black_death=True, **CHANGING), use_mask=True,
                            return_state=True, categorical_actions=False, seed=0)
    check_env_specs(env)
    env = PettingZooWrapper(env=se.parallel_env(black_death=True, **CHANGING), use_mask=True,
                            return_state=True, categorical_actions=False, seed=4)
    torch.manual_seed(0)
    td = env.rollout(60, break_when_any_done=False)  # 3 episodes of 20 steps, reset twice inside
    assert td["next", "truncated"][:, 0].nonzero().flatten().tolist() == [19, 39, 59]
    ref = se.parallel_env(**CHANGING)
    agents = ref.possible_agents
    acts = td["robot", "action"].numpy()
    ref.reset(seed=4)  # the wrapper's own reset at construction (seed=4); the rollout's continues
    sizes, failed = set(), 0
    for k in range(60):
        if k % 20 == 0:
            obs, infos = ref.reset()
            sizes.add(len(ref.agents))
        root = td["robot", "observation"][k].numpy()
        active = td["robot", "info", "active"][k].numpy()
        for i, a in enumerate(agents):
            # a robot failed in the last step still holds that step's real observation
            np.testing.assert_array_equal(root[i], obs[a] if a in obs else 0.0)
            assert active[i] == (1.0 if a in ref.agents else 0.0)
        before = list(ref.agents)
        obs, rew, term, _, infos = ref.step({a: acts[k, agents.index(a)] for a in before})
        got = td["next", "robot", "reward"][k, :, 0].numpy()
        np.testing.assert_array_equal(got, np.float32([rew.get(a, 0.0) for a in agents]))  # TorchRL's float32
        nxt = td["next", "robot", "observation"][k].numpy()
        for i, a in enumerate(agents):
            np.testing.assert_array_equal(nxt[i], obs[a] if a in obs else 0.0)
        failed += sum(term.values())
    assert min(sizes) < 6 and failed >= 2, (sizes, failed)
    assert td["robot", "mask"].all()  # TorchRL's own mask: every agent is in env.agents


def test_supersuit_black_death_v3_never_ends_a_truncated_episode_and_the_option_does():
    """SuperSuit 3.11's ``black_death_v3`` ends an episode only when every agent is both
    terminated and truncated (``terminations & truncations``; SuperSuit PR #265 makes it
    ``|``): our episodes end by truncation alone, so the step after the time limit raises.
    Its vector env refuses a drawn size. ``black_death=True`` needs neither wrapper."""
    import supersuit as ss

    env = ss.black_death_v3(se.parallel_env(**CHANGING))
    env.reset(seed=0)
    with pytest.raises(RuntimeError, match="step\\(\\) called on a finished episode"):
        for _ in range(21):
            env.step({a: np.zeros(2, np.float32) for a in env.agents})
    venv = ss.pettingzoo_env_to_vec_env_v1(se.parallel_env(black_death=True, **CHANGING))
    assert venv.num_envs == 6
    _, infos = venv.reset(seed=0)
    ends, masked_steps = [], 0
    for t in range(50):  # through two episode ends: the vector env resets the swarm itself
        masked = np.array([i["active"] == 0.0 for i in infos])  # before the step
        obs, rew, _, trunc, infos = venv.step(np.zeros((6, 2), np.float32))  # then the next episode's
        assert not rew[masked].any()
        masked_steps += masked.sum()
        if trunc.all():
            ends.append(t)
    assert ends == [19, 39] and masked_steps > 0


def test_supersuit_and_sb3_train_on_a_drawn_size_with_failures():
    import supersuit as ss
    from stable_baselines3 import PPO

    venv = ss.pettingzoo_env_to_vec_env_v1(se.parallel_env(black_death=True, **CHANGING))
    venv = ss.concat_vec_envs_v1(venv, 2, num_cpus=0, base_class="stable_baselines3")
    venv.venv.reset(seed=0)  # docs/ecosystem.md, pitfalls: not venv.reset(seed=0)
    torch.manual_seed(0)
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=96, n_epochs=1, device="cpu")
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(total_timesteps=12 * 64)  # 64 steps of 12 robot slots: three episode ends
    assert model.num_timesteps == 12 * 64
    assert any(not torch.equal(a, b) for a, b in zip(before, model.policy.parameters(), strict=True))
