"""The native SB3 VecEnv: equivalence with the ParallelEnv, seeding, auto-reset, plumbing."""

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import swarm_env as se  # noqa: E402
from swarm_env.vec_env import SwarmVecEnv  # noqa: E402

OPTS = dict(n_robots=5, init_radius=1.0, max_cycles=40, range_noise=0.02, dropout=0.1,
            randomize={"mass": 0.3, "friction": (0.5, 2.0), "motor": 0.2})


def _actions(rng, shape):
    return rng.uniform(-1.1, 1.1, size=shape)


@pytest.mark.parametrize("level", ["torque", "velocity"])
def test_vec_env_reproduces_the_parallel_env_step_for_step(level):
    """World w of the VecEnv seeded with s equals parallel_env reset(seed=s + w)."""
    E, N = 3, OPTS["n_robots"]
    venv = SwarmVecEnv(n_worlds=E, action_level=level, **OPTS)
    venv.seed(100)
    obs_v = venv.reset()
    envs = [se.parallel_env(action_level=level, **OPTS) for _ in range(E)]
    obs_p = [e.reset(seed=100 + w)[0] for w, e in enumerate(envs)]
    rng = np.random.default_rng(0)
    for _ in range(OPTS["max_cycles"]):
        for w in range(E):
            np.testing.assert_array_equal(obs_v[w * N:(w + 1) * N], np.stack(list(obs_p[w].values())))
        act = _actions(rng, (E * N, 2))
        obs_v, rew_v, done_v, info_v = venv.step(act)
        for w, e in enumerate(envs):
            act_w = {a: act[w * N + i] for i, a in enumerate(e.possible_agents)}
            obs_p[w], rew_p, _, trunc_p, _ = e.step(act_w)
            np.testing.assert_array_equal(rew_v[w * N:(w + 1) * N], np.float32(list(rew_p.values())))
            assert done_v[w * N] == trunc_p["robot_0"]
    # at the end, the terminal observation is the ParallelEnv's last one
    assert done_v.all()
    for w in range(E):
        term = np.stack([info_v[w * N + i]["terminal_observation"] for i in range(N)])
        np.testing.assert_array_equal(term, np.stack(list(obs_p[w].values())))
        assert all(info_v[w * N + i]["TimeLimit.truncated"] for i in range(N))
        assert all(info_v[w * N + i]["episode"]["l"] == OPTS["max_cycles"] for i in range(N))


def test_auto_reset_continues_the_world_generators():
    venv = SwarmVecEnv(n_worlds=2, n_robots=4, init_radius=1.0, max_cycles=3)
    venv.seed(5)
    first = venv.reset()
    for _ in range(3):
        obs, _, dones, _ = venv.step(np.zeros((8, 2)))
    assert dones.all()
    # the next episode starts from a new swarm drawn by the same generators
    e = se.parallel_env(n_robots=4, init_radius=1.0, max_cycles=3)
    e.reset(seed=5)
    for _ in range(3):
        e.step({a: np.zeros(2) for a in e.agents})
    second = e.reset()[0]
    np.testing.assert_array_equal(obs[:4], np.stack(list(second.values())))
    assert not np.array_equal(obs, first)


def test_ppo_with_seed_is_reproducible():
    from stable_baselines3 import PPO

    def train():
        venv = SwarmVecEnv(n_worlds=2, n_robots=3, init_radius=1.0, max_cycles=20)
        model = PPO("MlpPolicy", venv, n_steps=16, batch_size=32, n_epochs=2, seed=3, device="cpu")
        model.learn(200)
        return np.concatenate([p.detach().numpy().ravel() for p in model.policy.parameters()])

    a, b = train(), train()
    np.testing.assert_array_equal(a, b)


def test_options_and_plumbing():
    venv = SwarmVecEnv(n_worlds=2, n_robots=3, init_radius=1.0, max_cycles=5, render_mode="rgb_array")
    pos = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    venv.set_options({"positions": pos})
    venv.reset()
    np.testing.assert_allclose(venv.world.state.pos, np.stack([pos, pos]))
    assert venv.get_attr("render_mode") == ["rgb_array"] * 6
    assert venv.get_attr("n_robots", indices=[0, 4]) == [3, 3]
    venv.set_attr("render_mode", None)
    assert venv.render_mode is None
    assert venv.env_method("seed", 1, indices=[0]) == [[1, 1, 1, 2, 2, 2]]
    assert venv.env_is_wrapped(object) == [False] * 6
    venv.render_mode = "rgb_array"
    frame = venv.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3
    with pytest.warns(UserWarning, match="unknown option"):
        venv.set_options({"colour": 1})
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((5, 2)))
    bad = np.zeros((6, 2))
    bad[4, 0] = np.nan
    with pytest.raises(ValueError, match="robot_1"):
        venv.step(bad)
    with pytest.raises(TypeError):
        SwarmVecEnv(n_worlds=1, task=venv.task, n_robots=3)


def test_infos_between_episode_ends_are_read_only_empty_dicts():
    """One shared empty dict per sub-env between episode ends: a dict for isinstance, copy
    and pickle, and writing to it raises instead of leaking into every sub-env."""
    import copy
    import pickle

    venv = SwarmVecEnv(n_worlds=2, n_robots=4, init_radius=1.0, max_cycles=3)
    venv.seed(0)
    venv.reset()
    _, _, dones, infos = venv.step(np.zeros((8, 2), dtype=np.float32))
    assert not dones.any() and len(infos) == 8
    assert all(isinstance(i, dict) and not i for i in infos)
    assert pickle.loads(pickle.dumps(infos)) == [{}] * 8 and copy.deepcopy(infos) == [{}] * 8
    with pytest.raises(TypeError, match="read-only"):
        infos[0]["x"] = 1
    venv.step(np.zeros((8, 2), dtype=np.float32))
    _, _, dones, infos = venv.step(np.zeros((8, 2), dtype=np.float32))
    assert dones.all() and "terminal_observation" in infos[3]
    infos[3]["mine"] = 1  # the episode-end dicts are the sub-env's own
    assert "mine" not in infos[4]
