"""The environment in the MARL ecosystem: TorchRL (and so BenchMARL), SuperSuit + SB3.

These are real tests: torchrl and supersuit come with the ``dev`` extra, so CI runs them.
"""

import numpy as np
import pytest

# imported, not skipped: the dev extra installs torchrl, so CI fails rather than skips
import torch  # noqa: E402
from torchrl.envs.libs.pettingzoo import PettingZooWrapper  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

import swarm_env as se
from swarm_env.parallel import ENV_IDS

SCENARIOS = sorted({kw["scenario"] for kw in ENV_IDS.values()})


def small(scenario: str, level: str, **kw):
    kw.setdefault("infos", "full")
    return se.parallel_env(scenario=scenario, action_level=level, n_robots=5, init_radius=1.0,
                           episode_seconds=0.15, **kw)


def test_state_space_is_declared_and_holds_state():
    e = small("formation", "torque")
    e.reset(seed=0)
    s = e.state()
    assert s.shape == e.state_space.shape and s.dtype == e.state_space.dtype
    assert e.state_space.contains(s)
    np.testing.assert_allclose(s[:, :2], e.world.state.pos[0], atol=1e-6)  # rows begin with x, y


# every scenario and level with the full infos; the default infos once (the same specs code)
@pytest.mark.parametrize("scenario, level, infos",
                         [(s, lv, "full") for s in SCENARIOS for lv in ("torque", "velocity")]
                         + [("formation", "torque", "robot")])
def test_torchrl_pettingzoo_wrapper_checks_specs_and_rolls_out_with_state(scenario, level, infos):
    raw = small(scenario, level, infos=infos)
    env = PettingZooWrapper(env=raw, return_state=True, categorical_actions=False, seed=0)
    check_env_specs(env)  # reset and step agree with the specs built from the reset's infos
    n_agents = len(raw.possible_agents)  # 5 robots; in "leader" robot 0 leads and is not an agent
    assert n_agents == (4 if scenario == "leader" else 5)
    assert list(env.group_map) == ["robot"] and len(env.group_map["robot"]) == n_agents
    td = env.rollout(20, break_when_any_done=False)
    assert td.batch_size == torch.Size([20])
    # the global state is the env's own state() after every step
    np.testing.assert_allclose(td["next", "state"][-1].numpy(), raw.state(), atol=1e-6)
    info = td["next", "robot", "info"]
    # every info key of the env is there, per robot, numeric and finite
    assert set(info.keys()) == set(raw.info_keys)
    for key in raw.info_keys:
        assert info[key].shape == (20, n_agents) and torch.isfinite(info[key]).all(), key
    # the rewards TorchRL reports are the env's: the same swarm stepped by hand
    ref = small(scenario, level)
    s0 = td["state"][0].numpy().astype(np.float64)  # x, y, beta of every robot at the reset
    ref.reset(seed=0, options={"positions": s0[:, :2], "headings": s0[:, 2]})
    np.testing.assert_allclose(ref.state(), td["state"][0].numpy(), atol=1e-6)
    acts = td["robot", "action"].numpy()
    for k in range(3):
        _, rew, _, _, infos = ref.step({a: acts[k, i] for i, a in enumerate(ref.possible_agents)})
        np.testing.assert_allclose(td["next", "robot", "reward"][k, :, 0].numpy(),
                                   [rew[a] for a in ref.possible_agents], rtol=1e-6, atol=1e-7)
        if raw.infos == "full":
            first = infos[ref.possible_agents[0]]
            assert float(info["swarm_time"][k, 0]) == pytest.approx(first["swarm_time"])
    # the episode ends by truncation after max_cycles = 15 periods, and TorchRL sees it
    trunc = td["next", "truncated"][:, 0].numpy()
    assert trunc[14] and not trunc[:14].any()


def test_supersuit_vector_env_with_sb3_learns_a_step():
    import supersuit as ss
    from stable_baselines3 import PPO

    env = ss.pettingzoo_env_to_vec_env_v1(small("formation", "torque"))
    env = ss.concat_vec_envs_v1(env, 1, num_cpus=0, base_class="stable_baselines3")
    assert env.num_envs == 5
    # no seed= here, nor env.reset(seed=...): both call the SuperSuit vector env's seed(),
    # which it lacks (docs/ecosystem.md, pitfalls); seed the inner vector env instead
    env.venv.reset(seed=0)
    torch.manual_seed(0)
    model = PPO("MlpPolicy", env, n_steps=16, batch_size=40, n_epochs=1, device="cpu")
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(total_timesteps=80)
    after = list(model.policy.parameters())
    assert model.num_timesteps >= 80
    assert any(not torch.equal(a, b) for a, b in zip(before, after, strict=True))
