"""Property-based checks (hypothesis) of invariants that must hold for any input."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import swarm_env as se
from swarm_env import controllers as ctl
from swarm_env.dynamics import body_to_wheel, coriolis_matrix
from swarm_env.sensing import sense

finite = st.floats(-50, 50, allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(2, 25), st.just(2)), elements=st.floats(-4, 4)),
       st.floats(0.2, 2.0), st.floats(1.01, 1.7))
def test_all_pairs_and_grid_sensing_agree(pos, delta, ratio):
    sr = delta * ratio
    a = sense(pos, delta, sr, k=4, diameter=0.15, method="all_pairs")
    b = sense(pos, delta, sr, k=4, diameter=0.15, method="grid")
    np.testing.assert_allclose(a.e_vec, b.e_vec, atol=1e-9)
    np.testing.assert_array_equal(a.count, b.count)
    np.testing.assert_array_equal(a.contacts, b.contacts)
    np.testing.assert_array_equal(a.onsets, b.onsets)
    assert np.all(np.isfinite(a.e_vec))


@settings(max_examples=100, deadline=None)
@given(arrays(np.float64, (8, 2), elements=finite), arrays(np.float64, (8, 2), elements=finite))
def test_command_shaping_always_respects_its_limits(raw, prev_raw):
    p = se.DPDParams()
    r, l, period = 0.025, 0.06, 0.01
    prev = ctl.shape_command(prev_raw, np.zeros((8, 2)), p, r, l, 1e6)  # any admissible command
    out = ctl.shape_command(raw, prev, p, r, l, period)
    assert np.all(np.abs(out[:, 0]) <= p.v_max + 1e-12)
    assert np.all(np.abs(out[:, 0] - prev[:, 0]) <= p.accel_max * period + 1e-12)
    assert np.all(np.abs(body_to_wheel(out[:, 0], out[:, 1], r, l)) <= p.wheel_speed_max + 1e-9)


@settings(max_examples=100, deadline=None)
@given(arrays(np.float64, (16, 2), elements=finite))
def test_coriolis_does_no_work(q_dot):
    C = coriolis_matrix(q_dot, se.RobotParams().a4)
    work = np.einsum("ni,nij,nj->n", q_dot, C, q_dot)
    np.testing.assert_allclose(work, 0.0, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 10.0), st.floats(-np.pi, np.pi))
def test_dpd_lyapunov_rate_is_negative(e_delta, psi):
    """Eq. (19) along the kinematic loop (8) under the commands (14), (16)."""
    p = se.DPDParams(eps_p=0.0)
    u_v, u_b = ctl.dpd_command(np.array(e_delta), np.array(psi), p)
    if e_delta == 0:
        return
    e_dot = -u_v * np.cos(psi)
    psi_dot = u_v * np.sin(psi) / e_delta - u_b
    v_dot = e_delta * e_dot + psi * psi_dot
    assert v_dot <= 1e-9


# --------------------------------------------------------------- the whole option space
# Every option of ``swarm_env.parallel_env`` has three pools of values:
#   VALID — accepted alone and together with any other option's valid values (the pools
#           are chosen mutually compatible: control periods are multiples of every dt, discs
#           are wide enough for 8 robots, arenas wider than the discs, ...);
#   BAD   — must be refused, whatever the other options are;
#   ODD   — extremes (huge, tiny) that may be accepted or refused, but never crash.
# An option set holds some valid options and at most two bad or odd ones. Built, it must
# run 10 steps with finite observations, rewards, infos and state; refused (at construction,
# or for the start disc at the first reset), it must raise a ValueError or TypeError naming
# one of its bad or odd options.

NAN, INF = float("nan"), float("inf")
WRONG_TYPES = ["1.0", True, None, [1.0]]
NOT_FINITE = [NAN, INF, -INF]
HUGE = [1e12, 1e300]
TINY = [1e-12, 5e-324]


def _fraction_or_pair():
    return st.one_of(st.floats(0.0, 0.2), st.tuples(st.floats(0.8, 1.0), st.floats(1.0, 1.2)))


VALID = {
    "scenario": st.sampled_from(["formation", "aggregation"]),
    "n_robots": st.integers(1, 8),
    "delta": st.floats(0.05, 3.0),
    "sensing_range": st.one_of(st.none(), st.floats(0.1, 5.0)),
    "allow_any_range": st.just(True),
    "init_radius": st.floats(1.0, 5.0),
    "init_min_separation": st.one_of(st.none(), st.floats(0.0, 0.3)),
    "action_level": st.sampled_from(["torque", "velocity"]),
    "episode_seconds": st.floats(0.01, 100.0),
    "max_cycles": st.one_of(st.none(), st.integers(1, 50)),
    "control_period": st.sampled_from([0.005, 0.01, 0.02, 0.05]),
    "dt": st.sampled_from([0.0025, 0.005]),
    "k_nearest": st.integers(0, 8),
    "range_noise": st.floats(0.0, 0.1),
    "bearing_noise": st.floats(0.0, 0.2),
    "dropout": st.floats(0.0, 0.9),
    "randomize": st.one_of(st.none(), st.dictionaries(
        st.sampled_from([f.name for f in dataclasses.fields(se.Randomization)]), _fraction_or_pair(),
        max_size=3)),
    "contacts": st.booleans(),
    "traction": st.booleans(),
    "mu": st.one_of(st.just(0.0), st.floats(1e-6, 2.0)),
    "arena_size": st.one_of(st.none(), st.floats(11.0, 40.0)),
    "contact_iterations": st.integers(1, 32),
    "position_iterations": st.integers(1, 8),
    "contact_slop": st.floats(0.0, 0.02),
    "reward": st.one_of(st.none(), st.dictionaries(
        st.sampled_from([f.name for f in dataclasses.fields(se.RewardParams)]), st.floats(0.1, 5.0),
        max_size=3)),
    "dpd": st.one_of(st.none(), st.fixed_dictionaries({}, optional={
        "k_dp": st.floats(0.5, 5.0), "k_dd": st.floats(0.5, 3.0), "lam": st.floats(1.0, 20.0),
        "v_max": st.floats(0.05, 0.5), "accel_max": st.one_of(st.just(INF), st.floats(0.1, 2.0)),
        "eps_p": st.floats(0.0, 0.05), "eps_p_exit": st.floats(1.0, 3.0),
        "eps_p_per_delta": st.one_of(st.none(), st.floats(0.0, 0.05)),
        "beta_acc_max": st.one_of(st.just(INF), st.floats(10.0, 200.0))})),
    "pd": st.one_of(st.none(), st.fixed_dictionaries({}, optional={
        "k_p": st.floats(0.5, 5.0), "k_d": st.floats(0.0, 0.5), "e_t_max": st.floats(1.0, 20.0)})),
    "sensing_method": st.sampled_from(["auto", "all_pairs", "grid"]),
    "robot": st.sampled_from([se.RobotParams(), se.RobotParams(m_c=1.5, diameter=0.12)]),
    # the scenario options (ScenarioParams): accepted, and inert, in the paper's scenarios
    "failure_rate": st.floats(0.0, 600.0),
    "leader_path": st.sampled_from(["lemniscate", "circle"]),
    "leader_speed": st.floats(0.01, 0.25),
    "leader_gain": st.floats(0.0, 5.0),
    "leader_gains": st.just((1.0, 4.0, 2.0)),
    "goal_radius": st.floats(0.8, 3.0),
    "goal_saturation": st.floats(0.05, 1.0),
    "obstacle_radius": st.sampled_from([(0.2, 0.3), (0.1, 0.1)]),
    "obstacle_field": st.just((2.5, 6.5, 2.5)),
    "obstacle_range": st.floats(0.1, 2.0),
    "k_obstacles": st.integers(0, 4),
}
_NUMBER_BAD = WRONG_TYPES + NOT_FINITE + [-1.0]
BAD = {
    "scenario": ["flocking", 1, None],
    "n_robots": [*_NUMBER_BAD, 0, 2.5, 10**9, (5, 3), (0, 3), (1, 2, 3), ("1", 2), (2, 2.5)],
    "delta": [*_NUMBER_BAD, 1e9],
    "sensing_range": [*_NUMBER_BAD[:2], *NOT_FINITE, -1.0, 0.0, 1e9],  # None is valid
    "allow_any_range": [1, "yes", None],
    "init_radius": [*_NUMBER_BAD, 0.0, 1e9],
    "init_min_separation": [*_NUMBER_BAD[:2], *NOT_FINITE, -1.0, 1e9, 100.0],  # 100 m: no disc holds it
    "action_level": ["force", None, 1],
    "episode_seconds": [*(v for v in _NUMBER_BAD if v is not None), 0.0],  # None: the scenario's
    "max_cycles": [*_NUMBER_BAD[:2], *NOT_FINITE, 0, -1, 2.5],
    "control_period": [*_NUMBER_BAD, 0.0, 2.0, 0.0037],
    "dt": [*_NUMBER_BAD, 0.0, 1.0, 1e-5],
    "k_nearest": [*_NUMBER_BAD, 65, 2.5],
    "range_noise": _NUMBER_BAD,
    "bearing_noise": _NUMBER_BAD,
    "dropout": [*_NUMBER_BAD, 1.0, 1.5],
    "randomize": [[0.3], "mass", 1.0, {"mass": 1.5}, {"mass": -0.1}, {"colour": 0.1}, {"mass": (2.0, 1.0)},
                  {"friction": (0.0, 1.0)}, {"motor": NAN}, {"inertia": (0.5, INF)}, {"mass": 0.9995},
                  {"traction": (1e-200, 1.0)}, {"friction": (1.0, 1e4)}, {"motor": (1.0, 2.0, 3.0)}],
    "contacts": [1, "no", None],
    "traction": [0, "yes", None],
    "mu": [*_NUMBER_BAD, 1001.0, 1e-12],
    "arena_size": [*_NUMBER_BAD[:2], *NOT_FINITE, -1.0, 0.0, 1e9, 1.0],
    "contact_iterations": [*_NUMBER_BAD, 0, 1001, 2.5],
    "position_iterations": [*_NUMBER_BAD, 0, 1001, 2.5],
    "contact_slop": [*_NUMBER_BAD, 0.05],
    "reward": [[1.0], "w_speed", {"w_speed": -1.0}, {"speed_scale": 0.0}, {"angle_scale": NAN},
               {"w_action": INF}, {"colour": 1.0}],
    "dpd": ["dpd", [1.0], {"k_dp": 0.0}, {"lam": NAN}, {"v_max": INF}, {"eps_p_exit": 0.5},
            {"eps_p": -0.01}, {"colour": 1.0}, {"k_dd": "1.3"}],
    "pd": ["pd", {"k_p": 0.0}, {"k_d": -0.1}, {"e_t_max": INF}, {"colour": 1.0}],
    "sensing_method": ["kdtree", None, 0],
    "robot": [{"r": 0.1}, "robot", 1],
    "failure_rate": [*_NUMBER_BAD, 1e5],
    "leader_path": ["spiral", 1, None],
    "leader_speed": [*_NUMBER_BAD, 0.0],
    "leader_gain": [*_NUMBER_BAD, 101.0],
    "leader_gains": [(1.0, 2.0), (1.0, -1.0, 2.0), (1.0, NAN, 1.0), "fast"],
    "goal_radius": [*_NUMBER_BAD, 0.0, 0.5],  # 0.5: below goal_hold = 0.75
    "goal_saturation": [*_NUMBER_BAD, 0.0],
    "obstacle_radius": [(0.3,), (0.5, 0.2), (0.0, 0.2), "big", (0.2, INF)],
    "obstacle_field": [(1.0, 0.0, 2.0), (1.0, 2.0), (0.0, 1.0, -1.0)],
    "obstacle_range": [*_NUMBER_BAD, 0.0],
    "k_obstacles": [*_NUMBER_BAD, 17, 2.5],
}
_NUMBERS = ("n_robots", "delta", "sensing_range", "init_radius", "init_min_separation", "episode_seconds",
            "max_cycles", "control_period", "dt", "k_nearest", "range_noise", "bearing_noise", "dropout",
            "mu", "arena_size", "contact_iterations", "position_iterations", "contact_slop")
ODD = {name: [*HUGE, *TINY, 10**6, 10**12] for name in _NUMBERS}
ODD.update({
    "dpd": [{"k_dp": 1e300}, {"lam": 1e-300}, {"v_max": 1e12}, {"wheel_speed_max": 1e300}, {"k_dd": 1e-12},
            {"eps_p": 1e300}, {"accel_max": 5e-324}],
    "pd": [{"k_p": 1e300}, {"k_d": 1e300}, {"e_t_max": 1e300}, {"k_p": 5e-324}],
    "reward": [{"w_speed": 1e300}, {"speed_scale": 5e-324}, {"angle_scale": 1e-300}, {"w_effort": 1e300}],
    "randomize": [{"mass": (1e-3, 1.0)}, {"inertia": (1.0, 1e3)}, {"motor": (1e-3, 1e3)},
                  {"traction": (1e-3, 1e3)}, {"friction": (1e-3, 1e-3)}],
})
OPTIONS = tuple(VALID)


@st.composite
def option_sets(draw):
    """``(options, odd)``: a keyword set for ``parallel_env`` and the names of its bad or
    odd options (empty: every value is valid and the set must build)."""
    names = draw(st.lists(st.sampled_from(OPTIONS), unique=True, max_size=10))
    options = {"n_robots": draw(VALID["n_robots"])}
    options.update({name: draw(VALID[name]) for name in names})
    if "sensing_range" in options:  # any range, so that delta and SR need not satisfy eq. (4)
        options["allow_any_range"] = True
    n_odd = draw(st.integers(0, 2))
    odd = draw(st.lists(st.sampled_from(OPTIONS), unique=True, min_size=n_odd, max_size=n_odd))
    must_fail = False
    for name in odd:
        pools = [st.sampled_from(BAD[name]).map(lambda v: (v, True))]
        if name in ODD:
            pools.append(st.sampled_from(ODD[name]).map(lambda v: (v, False)))
        value, bad = draw(st.one_of(pools))
        options[name] = value
        must_fail |= bad
    return options, tuple(odd), must_fail


def _names_in(name, value):
    """The option's name and, for a dict option, its keys: what an error may name."""
    return [name, *(value if isinstance(value, dict) else ())]


def _assert_refused_naming(options, odd, exc):
    msg = str(exc)
    assert odd, f"a valid option set was refused: {options}: {msg}"
    named = [n for name in odd for n in _names_in(name, options[name])]
    assert any(n in msg for n in named), f"the error names none of {named}: {msg}"


def _assert_finite_leaves(tree, where):
    """Every numeric leaf of ``tree`` (nested dicts and lists) is finite, the sentinel −1.0 or None."""
    if isinstance(tree, dict):
        for k, v in tree.items():
            _assert_finite_leaves(v, f"{where}[{k!r}]")
    elif isinstance(tree, (list, tuple)):
        for i, v in enumerate(tree):
            _assert_finite_leaves(v, f"{where}[{i}]")
    elif isinstance(tree, (bool, np.bool_, str)) or tree is None:
        return
    elif isinstance(tree, np.ndarray):
        assert np.all(np.isfinite(tree)), where
    else:
        assert math.isfinite(float(tree)) or tree == -1.0, f"{where} = {tree!r}"


def check_option_set(options, odd, must_fail):
    """Build ``parallel_env(**options)`` and run it 10 steps, or check its refusal (above).

    Every option is checked at construction, but for the start disc: a task may be run
    from given positions only, so whether the disc holds the swarm is checked when the
    first reset draws it.
    """
    try:
        env = se.parallel_env(**options)
    except (ValueError, TypeError) as exc:
        _assert_refused_naming(options, odd, exc)
        return
    try:
        obs, infos = env.reset(seed=0)
    except ValueError as exc:
        _assert_refused_naming(options, odd, exc)
        return
    assert not must_fail, f"a bad option set was accepted: {options}"
    rng = np.random.default_rng(0)
    for step in range(10):
        _assert_finite_leaves(obs, f"observations at step {step}")
        _assert_finite_leaves(infos, f"infos at step {step}")
        if not env.agents:  # an episode shorter than 10 periods
            obs, infos = env.reset()
            continue
        actions = {a: rng.uniform(-1.0, 1.0, 2).astype(np.float32) for a in env.agents}
        obs, rewards, _, _, infos = env.step(actions)
        _assert_finite_leaves(rewards, f"rewards at step {step}")
    _assert_finite_leaves(obs, "the last observations")
    _assert_finite_leaves(infos, "the last infos")
    assert np.all(np.isfinite(env.state())), "the state"
    env.close()


@settings(max_examples=60, deadline=None, derandomize=True, database=None)
@given(option_sets())
def test_every_option_set_runs_finite_or_is_refused_naming_the_option(case):
    check_option_set(*case)


SINGLE = [(name, v, True) for name in OPTIONS for v in BAD[name]] + [
    (name, v, False) for name in ODD for v in ODD[name]]


@pytest.mark.parametrize("name, value, bad", SINGLE, ids=[f"{n}={v!r}"[:40] for n, v, _ in SINGLE])
def test_every_bad_or_odd_value_alone_is_refused_or_runs_finite(name, value, bad):
    """Each value of the tables on its own, beside a small swarm and a given episode length
    (so that ``episode_seconds`` is checked even when ``max_cycles`` overrides it)."""
    check_option_set({"n_robots": 4, "max_cycles": 10, name: value}, (name,), bad)
