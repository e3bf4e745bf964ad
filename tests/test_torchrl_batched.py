"""The native TorchRL env over the batched engine (baselines.torchrl_batched): its specs
pass TorchRL's check, a rollout of E worlds equals E ParallelEnvs (black death) seeded
alike step for step, partial resets included, its masks follow drawn sizes and failures,
one seed gives one rollout, and the backend trains on several worlds."""

import numpy as np
import pytest
import torch

pytest.importorskip("torchrl")

import swarm_env  # noqa: E402
from baselines import torchrl_backend as tb  # noqa: E402
from baselines.torchrl_batched import SwarmTorchRLEnv  # noqa: E402
from swarm_env.dynamics import ROLE_ABSENT, ROLE_ACTIVE, ROLE_STOPPED  # noqa: E402

#: drawn sizes and failures fast enough that worlds end (all their robots failed) at
#: different steps, so TorchRL resets some worlds and not the others
CHANGING = {"n_robots": (2, 4), "failure_rate": 900.0, "init_radius": 1.0, "episode_seconds": 0.25}
CASES = {
    "changing": CHANGING,
    "leader": {"scenario": "leader", "n_robots": (3, 5), "failure_rate": 300.0, "init_radius": 1.0,
               "episode_seconds": 0.2},
    "obstacles": {"scenario": "obstacles", "n_robots": (2, 3), "failure_rate": 900.0,
                  "episode_seconds": 0.25},
    "velocity_10hz": {"n_robots": 4, "init_radius": 1.0, "episode_seconds": 1.0, "action_level": "velocity",
                      "policy_period": 0.05, "residual": True},
}


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


@pytest.mark.parametrize("n_worlds", [None, 3])
def test_the_specs_pass_torchrls_check(n_worlds):
    from torchrl.envs.utils import check_env_specs

    for options in (CHANGING, CASES["leader"]):
        env = SwarmTorchRLEnv(n_worlds, seed=0, **options)
        check_env_specs(env)
        lead = () if n_worlds is None else (n_worlds,)
        n = env.n_agents
        assert env.batch_size == torch.Size(lead)
        assert env.observation_spec["robot", "observation"].shape == lead + (n, env.layout.size)
        assert env.observation_spec["state"].shape == lead + (env.N, 14)
        assert env.full_action_spec["robot", "action"].shape == lead + (n, 2)
        assert env.full_reward_spec["robot", "reward"].shape == lead + (n, 1)
        assert env.full_done_spec["robot", "terminated"].shape == lead + (n, 1)
        assert env.full_done_spec["done"].shape == lead + (1,)


def _pz_step_arrays(env, obs, rewards, terms, truncs, infos):
    agents = env.possible_agents
    return (np.stack([obs[a] for a in agents]), np.array([rewards[a] for a in agents], np.float32),
            np.array([terms[a] for a in agents]), np.array([truncs[a] for a in agents]),
            np.array([infos[a]["active"] for a in agents], np.float32))


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_rollout_equals_separate_parallel_envs_seeded_alike(case):
    """World ``w`` of a seed-``s`` env equals ``parallel_env(black_death=True)`` reset with
    ``s + w``, then reset without a seed at each of its episode ends, under the same actions:
    observations, rewards, terminated / truncated, the mask and the global state, bit for
    bit, through TorchRL's own auto-reset (``step_and_maybe_reset``, one world at a time)."""
    options, E, seed, steps = CASES[case], 3, 11, 90
    env = SwarmTorchRLEnv(E, seed=seed, **options)
    pzs = [swarm_env.parallel_env(black_death=True, **options) for _ in range(E)]
    first = [pz.reset(seed=seed + w) for w, pz in enumerate(pzs)]
    td = env.reset()
    for w, (obs, _) in enumerate(first):
        np.testing.assert_array_equal(td["robot", "observation"][w].numpy(),
                                      np.stack([obs[a] for a in pzs[w].possible_agents]))
        np.testing.assert_array_equal(td["state"][w].numpy(), pzs[w].state())
    g = np.random.default_rng(0)
    ends = np.zeros(E, int)
    partial = 0
    for _ in range(steps):
        act = g.uniform(-1, 1, size=(E, env.n_agents, 2)).astype(np.float32)
        td["robot", "action"] = torch.from_numpy(act)
        stepped, td = env.step_and_maybe_reset(td)
        nxt = stepped["next"]
        done_w = nxt["done"][:, 0].numpy()
        partial += bool(done_w.any() and not done_w.all())
        for w, pz in enumerate(pzs):
            out = pz.step({a: act[w, i] for i, a in enumerate(pz.possible_agents)})
            obs, rew, term, trunc, active = _pz_step_arrays(pz, *out)
            np.testing.assert_array_equal(nxt["robot", "observation"][w].numpy(), obs)
            np.testing.assert_array_equal(nxt["robot", "reward"][w, :, 0].numpy(), rew)
            np.testing.assert_array_equal(nxt["robot", "terminated"][w, :, 0].numpy(), term)
            np.testing.assert_array_equal(nxt["robot", "truncated"][w, :, 0].numpy(), trunc)
            np.testing.assert_array_equal(nxt["robot", "info", "active"][w].numpy(), active)
            np.testing.assert_array_equal(nxt["robot", "mask"][w].numpy(), active > 0.5)
            np.testing.assert_array_equal(nxt["state"][w].numpy(), pz.state())
            assert bool(done_w[w]) == bool(term.any() or trunc.any())
            assert bool(nxt["terminated"][w, 0]) == bool(term.any())
            if done_w[w]:
                ends[w] += 1
                obs, infos = pz.reset()  # no seed: the world's generator draws on
                np.testing.assert_array_equal(td["robot", "observation"][w].numpy(),
                                              np.stack([obs[a] for a in pz.possible_agents]))
                np.testing.assert_array_equal(td["robot", "info", "active"][w].numpy(),
                                              [infos[a]["active"] for a in pz.possible_agents])
                np.testing.assert_array_equal(td["state"][w].numpy(), pz.state())
    assert ends.min() >= 1  # every world ended an episode and went on from a reset
    if case in ("changing", "obstacles"):
        assert partial > 0  # and some ended while others went on (their obstacles redrawn alone)


def test_masks_follow_drawn_sizes_and_failures():
    """The mask is true exactly for the agent rows whose role is a member (the global
    state's last column); an absent robot is masked all episode, a failed one from the step
    at which it failed to the episode's end; a robot masked before a step earns 0 and observes
    zeros after it (a failing one earns and observes its real values in the step it fails);
    the drawn sizes span the range."""
    env = SwarmTorchRLEnv(6, seed=3, **CHANGING)
    with torch.no_grad():
        data = env.rollout(120, break_when_any_done=False)
    for td in (data, data["next"]):
        mask = td["robot", "mask"]
        role = td["state"][..., -1]
        assert torch.equal(mask, role == ROLE_ACTIVE)
        assert torch.equal(td["robot", "info", "active"], mask.float())
    role = data["state"][..., -1]
    sizes = (role != ROLE_ABSENT).sum(-1)
    assert set(sizes.unique().tolist()) == {2, 3, 4}
    nxt_role = data["next", "state"][..., -1]
    failed = (role == ROLE_ACTIVE) & (nxt_role == ROLE_STOPPED)
    assert failed.any()
    idle = ~data["robot", "mask"]  # masked before the step: earns 0, observes zeros
    assert (data["next", "robot", "reward"][..., 0][idle] == 0).all()
    assert (data["next", "robot", "observation"][idle] == 0).all()
    assert (data["next", "robot", "reward"][..., 0][failed] != 0).all()  # it acted in that step
    assert (data["next", "robot", "observation"][failed].abs().sum(-1) > 0).all()  # its real last one


def test_one_seed_gives_one_rollout_and_set_seed_repeats_it():
    def rollout(env):
        torch.manual_seed(0)
        with torch.no_grad():
            return env.rollout(50, break_when_any_done=False)

    a = rollout(SwarmTorchRLEnv(2, seed=5, **CHANGING))
    b = rollout(SwarmTorchRLEnv(2, seed=5, **CHANGING))
    env = SwarmTorchRLEnv(2, **CHANGING)
    env.set_seed(5)
    c = rollout(env)
    for other in (b, c):
        assert (a == other).all()
    d = rollout(SwarmTorchRLEnv(2, seed=6, **CHANGING))
    assert not torch.equal(a["state"], d["state"])


def test_reset_worlds_equals_a_full_reset_of_that_world():
    """BatchedSwarm.reset_worlds: the reset world is the world a full reset draws from the
    same generator; the other worlds keep their state."""
    from gymnasium.utils import seeding

    from swarm_env.batched import BatchedSwarm

    task = swarm_env.make_task(**CHANGING)
    world = BatchedSwarm(task, 3)
    world.reset([seeding.np_random(s)[0] for s in (0, 1, 2)])
    world.step(np.zeros((3, world.N, 2)))
    kept = world.state.x.copy()
    obs = world.reset_worlds(np.array([1]), [seeding.np_random(7)[0]])
    fresh = BatchedSwarm(task, 1)
    want = fresh.reset([seeding.np_random(7)[0]])
    np.testing.assert_array_equal(obs[1], want[0])
    np.testing.assert_array_equal(world.state.x[1], fresh.state.x[0])
    np.testing.assert_array_equal(world.state.x[[0, 2]], kept[[0, 2]])
    np.testing.assert_array_equal(world.global_state()[1], fresh.global_state()[0])
    with pytest.raises(ValueError, match="distinct indices below 3"):
        world.reset_worlds(np.array([3]), [seeding.np_random(0)[0]])


def test_the_backend_trains_on_several_worlds(tmp_path):
    """``n_worlds`` in the config: batches of ``frames_per_batch`` env steps over the worlds,
    episode returns counted per world, a policy that loads; a bad ``n_worlds`` is refused."""
    cfg = tb.TorchRLConfig(frames_per_batch=100, minibatch=50, epochs=1, hidden=8, n_worlds=4)
    res = tb.train("mappo", CHANGING, 1200, tmp_path / "run", cfg=cfg, log_every_s=1e9)
    assert res["timesteps_done"] == 1200 and res["n_agents"] == 4 and res["hyperparameters"]["n_worlds"] == 4
    env, actor, critic, meta = tb.build("mappo", CHANGING, cfg)
    assert env.batch_size == torch.Size([4]) and meta["state_rows"] == 4
    pol = tb.load_torchrl_policy(tmp_path / "run")
    assert pol.act(np.zeros((2, 4, meta["obs_dim"]), np.float32)).shape == (2, 4, 2)
    for bad in (0, 3, True):
        with pytest.raises(ValueError, match="n_worlds"):
            tb.TorchRLConfig(frames_per_batch=100, minibatch=50, n_worlds=bad)


def test_the_pettingzoo_wrapper_path_is_still_there():
    """make_torchrl_env(wrapper=True): one world through TorchRL's PettingZooWrapper, with
    the keys of the batched env (it is the reference the batched env replaced)."""
    wrapped, _ = tb.make_torchrl_env(CHANGING, 0, wrapper=True)
    native, _ = tb.make_torchrl_env(CHANGING, 0)
    keys = set(wrapped.observation_spec.keys(True, True))
    assert keys <= set(native.observation_spec.keys(True, True))
    assert set(native.observation_spec.keys(True, True)) - keys == {("robot", "mask")}
    assert set(wrapped.full_done_spec.keys(True, True)) == set(native.full_done_spec.keys(True, True))
