"""The measured thread count (swarm_env.threads): the chooser against a fake clock and fake
call times, and the engine's results unchanged whatever counts it picks."""

import numba
import numpy as np
import pytest

import swarm_env as se
from swarm_env import engine, threads
from swarm_env.threads import PROBE_CALLS, PROBE_MAX_S, PROBE_MIN_S, ThreadChooser


class FakeMachine:
    """Calls whose wall time is ``cost[threads]`` seconds; the clock advances by each call."""

    def __init__(self, cost):
        self.t = 0.0
        self.cost = dict(cost)
        self.chooser = ThreadChooser(clock=lambda: self.t)
        self.spent: dict[int, float] = {}

    def call(self, top=2):
        n = self.chooser.count(top)
        dt = self.cost[n]
        self.t += dt
        self.spent[n] = self.spent.get(n, 0.0) + dt
        self.chooser.record(n, dt)
        return n

    def run(self, seconds, top=2):
        end = self.t + seconds
        while self.t < end:
            self.call(top)


def test_the_faster_count_is_kept_and_the_slower_costs_little():
    # a busy machine: two spinning threads are 10x slower than one
    m = FakeMachine({1: 1e-3, 2: 1e-2})
    m.run(60.0)
    assert m.chooser.current == 1
    # after the start, the 2-thread probes cost at most MAX_OVERHEAD of the time
    m.spent.clear()
    m.run(60.0)
    assert m.spent.get(2, 0.0) / 60.0 <= threads.MAX_OVERHEAD + 1e-9
    assert m.spent.get(2, 0.0) > 0  # it still probes


def test_a_quiet_machine_keeps_every_thread():
    m = FakeMachine({1: 1.5e-3, 2: 1e-3})
    m.run(30.0)
    assert m.chooser.current == 2
    m.spent.clear()
    m.run(30.0)
    # probes of one thread: PROBE_CALLS calls every PROBE_MAX_S at most
    assert m.spent.get(1, 0.0) <= (30.0 / PROBE_MAX_S + 1) * PROBE_CALLS * 1.5e-3


def test_a_change_of_load_is_followed_within_the_longest_wait():
    m = FakeMachine({1: 1.5e-3, 2: 1e-3})
    m.run(20.0)
    assert m.chooser.current == 2
    m.cost[2] = 2e-2  # other processes start: the threads stall
    t0 = m.t
    while m.chooser.current != 1:
        m.call()
        assert m.t - t0 < PROBE_MAX_S + 0.5
    m.cost[2] = 1e-3  # and stop
    t0 = m.t
    while m.chooser.current != 2:
        m.call()
        assert m.t - t0 < PROBE_MAX_S + 0.5


def test_the_first_call_at_a_count_is_not_a_timing():
    """A first call that compiles (20 s) does not count against its thread count."""
    m = FakeMachine({1: 2e-3, 2: 1e-3})
    first = {1: 20.0, 2: 20.0}
    for _ in range(200):
        n = m.chooser.count(2)
        dt = first.pop(n, m.cost[n])
        m.t += dt
        m.chooser.record(n, dt)
    assert m.chooser.current == 2
    assert m.chooser.seconds(2) == pytest.approx(1e-3)
    assert m.chooser.seconds(1) == pytest.approx(2e-3)


def test_one_noisy_call_does_not_switch():
    """A count is judged by the faster of PROBE_CALLS calls: one slow call of the current
    count (a page-faulting one) does not hand the work to a slower count."""
    m = FakeMachine({1: 1.5e-3, 2: 1e-3})
    m.run(5.0)
    seq = iter([5e-3] + [1e-3] * 10_000)
    for _ in range(5000):
        n = m.chooser.count(2)
        dt = next(seq) if n == 2 else m.cost[1]
        m.t += dt
        m.chooser.record(n, dt)
    assert m.chooser.current == 2 and m.chooser.switches == 0


def test_candidates():
    assert ThreadChooser.candidates(1) == [1]
    assert ThreadChooser.candidates(2) == [1, 2]
    assert ThreadChooser.candidates(16) == [1, 8, 16]
    assert PROBE_MIN_S < PROBE_MAX_S


def test_the_engine_gives_the_same_bits_whatever_counts_are_chosen(monkeypatch):
    """Every call at another thread count (1, 2, 1, ...) against the fixed count: the same
    states and outputs, bit for bit."""
    if numba.get_num_threads() < 2:
        pytest.skip("needs 2 threads")
    task = se.make_task(n_robots=21, range_noise=0.01)
    E = 32  # 672 robots: above SERIAL_MAX_AGENTS, so the threaded driver runs

    def rollout():
        rngs = [np.random.default_rng(s) for s in range(E)]
        state, _ = engine.reset(task, engine.initial_state(task, rngs))
        act = np.random.default_rng(3).uniform(-1, 1, (40, E, 21, 2))
        outs = []
        for a in act:
            state, out = engine.control_period(task, state, a)
            outs.append((state.x.copy(), out.obs.copy(), out.world.copy()))
        return outs

    monkeypatch.setattr(engine, "ADAPTIVE", False)
    fixed = rollout()
    counts = iter([1, 2] * 1000)
    monkeypatch.setattr(engine, "ADAPTIVE", True)
    monkeypatch.setattr(ThreadChooser, "count", lambda self, top: next(counts))
    task.engine._choosers.clear()
    varied = rollout()
    for a, b in zip(fixed, varied, strict=True):
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x, y)


def test_limit_threads_caps_every_call_and_refuses_nonsense(monkeypatch):
    seen = []
    real = ThreadChooser.count

    def spy(self, top):
        seen.append(top)
        return real(self, top)

    monkeypatch.setattr(ThreadChooser, "count", spy)
    task = se.make_task(n_robots=21)
    rngs = [np.random.default_rng(s) for s in range(32)]
    state, _ = engine.reset(task, engine.initial_state(task, rngs))
    seen.clear()
    try:
        threads.limit_threads(1)
        assert threads.max_threads() == 1
        engine.control_period(task, state, np.zeros((32, 21, 2)))
        assert seen == []  # capped at one thread: the serial driver, nothing to choose
        threads.limit_threads(None)
        engine.control_period(task, state, np.zeros((32, 21, 2)))
        assert seen == ([numba.get_num_threads()] if numba.get_num_threads() > 1 else [])
    finally:
        threads.limit_threads(None)
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(ValueError, match="limit_threads"):
            threads.limit_threads(bad)


def test_the_env_variable_cap_is_read_and_checked(monkeypatch):
    monkeypatch.setenv("SWARM_ENV_MAX_THREADS", "3")
    assert threads._env_limit() == 3
    monkeypatch.setenv("SWARM_ENV_MAX_THREADS", "zero")
    with pytest.raises(ValueError, match="SWARM_ENV_MAX_THREADS='zero'"):
        threads._env_limit()


def test_keep_freed_memory_is_set_once_on_glibc_and_can_be_refused():
    import platform
    import subprocess
    import sys

    code = ("from swarm_env import threads; a = threads.keep_freed_memory(); "
            "print(a, threads.keep_freed_memory() is a)")
    for env, expect in (({}, platform.system() == "Linux" and platform.libc_ver()[0] == "glibc"),
                        ({"SWARM_ENV_MALLOPT": "0"}, False)):
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                             env={**__import__("os").environ, **env}, timeout=300)
        assert out.stdout.split() == [str(expect), "True"]


@pytest.mark.slow
def test_train_py_runs_torch_on_the_threads_it_was_given(tmp_path):
    """numba's OpenMP layer sets OpenMP's thread count when it launches its pool, and torch
    reads its own from the same runtime (libgomp): ``train.py --torch-threads 1`` ran torch
    on 2 threads until the engine put OpenMP's count back (``threads.numba_threads``)."""
    import os
    import subprocess
    import sys

    pytest.importorskip("stable_baselines3")
    if (os.cpu_count() or 1) < 2:
        pytest.skip("needs two cores for a threaded kernel call")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, NUMBA_NUM_THREADS="2")
    cmd = [sys.executable, "train.py", "--timesteps", "20000", "--torch-threads", "1", "--out", str(tmp_path)]
    out = subprocess.run(cmd, cwd=root, env=env, capture_output=True, text=True, timeout=900, check=True)
    assert "threads: torch 1," in out.stderr, out.stderr[-2000:]
