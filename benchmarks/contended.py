"""The engine on a busy machine: the thread counts beside K CPU-bound processes.

RL training shares the cores (torch's threads, env runners, a second experiment), and
numba's OpenMP threads spin at every parallel region's barrier, so a descheduled thread
stalls the other (``docs/performance.md``, "On a busy machine"). This group times
:class:`swarm_env.vec_env.SwarmVecEnv` (zero actions) at N = 21 E = 1, N = 1,000 E = 1,
N = 21 E = 64, N = 21 E = 1,024 and N = 10,000 E = 1, each three ways:

* ``measured`` — the default: each call's thread count chosen by timing the calls
  (:mod:`swarm_env.threads`);
* ``fixed`` — every call on all of numba's threads (the default before, and
  ``SWARM_ENV_THREADS=fixed``);
* ``1 thread`` — ``numba.set_num_threads(1)``;

each first run for ``WARM_S`` seconds untimed (the steady state of a long run), then
interleaved in rounds, first on the machine as it is (*quiet*, if nothing else runs),
then beside K busy-looping processes (*contended*; K = the number of cores). The targets:
contended, the default ≥ 0.9× one thread; quiet, the default ≥ 0.95× fixed.

``train_under_load`` times ``train.py`` (SB3 PPO, 1 M robot-steps) quiet and beside the
same K processes (target: loaded ≤ 2.5× quiet).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numba
import numpy as np

ROOT = Path(__file__).resolve().parents[1]

#: (N, E) of the group
SIZES = [(21, 1), (1000, 1), (21, 64), (21, 1024), (10_000, 1)]
MODES = ("measured", "fixed", "1 thread")
#: untimed seconds of each case before the rounds (every mode alike): the steady state of a
#: long run, past the measured mode's first probes
WARM_S = 2.0


def _spin(stop) -> None:  # a CPU-bound process: the load
    while not stop.is_set():
        for _ in range(100_000):
            pass


class Load:
    """``k`` busy-looping processes while the context is open (they inherit this
    process's scheduling group, so they compete with it as another job would)."""

    def __init__(self, k: int):
        self.k = k
        self.procs: list = []

    def __enter__(self):
        ctx = mp.get_context("spawn")
        self.stop = ctx.Event()
        self.procs = [ctx.Process(target=_spin, args=(self.stop,), daemon=True) for _ in range(self.k)]
        for p in self.procs:
            p.start()
        time.sleep(0.5)
        return self

    def __exit__(self, *exc):
        self.stop.set()
        for p in self.procs:
            p.join(timeout=5)
            if p.is_alive():
                p.kill()


def _mode_switch(mode: str, engine_module) -> Callable[[], Callable[[], None]]:
    def enter():
        adaptive, threads = engine_module.ADAPTIVE, numba.get_num_threads()
        if mode == "fixed":
            engine_module.ADAPTIVE = False
        elif mode == "1 thread":
            numba.set_num_threads(1)

        def undo():
            engine_module.ADAPTIVE = adaptive
            numba.set_num_threads(threads)

        return undo

    return enter


def thread_cases(case_type, sizes=SIZES) -> list:
    """One :class:`benchmarks.bench_step.Case` per size and mode (a VecEnv of its own each,
    so that the measured mode's chooser keeps its own state across the rounds)."""
    from swarm_env import engine
    from swarm_env.vec_env import SwarmVecEnv

    cases = []
    for n, e in sizes:
        for mode in MODES:
            r = 1.5 if n == 21 else float(np.sqrt(n / np.pi))
            venv = SwarmVecEnv(n_worlds=e, n_robots=n, init_radius=r, max_cycles=10**9)
            venv.seed(0)
            venv.reset()
            zero = np.zeros((venv.num_envs, 2), np.float32)
            cases.append(case_type(f"SwarmVecEnv zero actions, threads {mode}", n, e,
                                   lambda v=venv, a=zero: v.step(a), _mode_switch(mode, engine)))
    return cases


def ratios(cases, load: str) -> list[dict]:
    """Per size: measured / 1 thread and measured / fixed, the median of the rounds' ratios."""
    out = []
    by = {(c.n_robots, c.n_worlds, c.name.rsplit("threads ", 1)[1]): np.array(c.rates) for c in cases}
    for n, e in sorted({(c.n_robots, c.n_worlds) for c in cases}, key=SIZES.index):
        m, f, one = (by[n, e, mode] for mode in MODES)
        out.append({"load": load, "n_robots": n, "n_worlds": e,
                    "measured_over_one": float(np.median(m / one)),
                    "measured_over_fixed": float(np.median(m / f)),
                    "fixed_over_one": float(np.median(f / one)),
                    "range_measured_over_one": [float((m / one).min()), float((m / one).max())],
                    "range_measured_over_fixed": [float((m / f).min()), float((m / f).max())]})
    return out


def train_under_load(k: int, timesteps: int = 1_000_000) -> dict:
    """Wall time of ``train.py --timesteps`` quiet and beside ``k`` busy processes [s]."""
    out = {}
    for label, load in (("quiet", 0), ("loaded", k)):
        with tempfile.TemporaryDirectory() as d, Load(load):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, str(ROOT / "train.py"), "--timesteps", str(timesteps),
                            "--out", str(Path(d) / "run")], cwd=ROOT, check=True, capture_output=True,
                           timeout=1800, env=dict(os.environ))
            out[label] = time.perf_counter() - t0
    out["ratio"] = out["loaded"] / out["quiet"]
    return out


def main(argv=None) -> int:
    """This group alone: ``python -m benchmarks.contended [--seconds 8] [--rounds 4] [--train-load]``."""
    import argparse

    from benchmarks.bench_step import Case, interleaved

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], allow_abbrev=False)
    ap.add_argument("--seconds", type=float, default=8.0, help="timed seconds per case in all rounds")
    ap.add_argument("--rounds", type=int, default=4, help="rounds the cases are interleaved in")
    ap.add_argument("--train-load", action="store_true", help="also time train.py quiet and loaded")
    args = ap.parse_args(argv)
    k = os.cpu_count() or 2
    print(f"numba {numba.__version__}, {numba.get_num_threads()} threads, {k} cores")
    for load, procs in (("quiet", 0), (f"beside {k} CPU-bound processes", k)):
        cases = thread_cases(Case)
        with Load(procs):
            interleaved(cases, args.seconds, args.rounds, warm_s=WARM_S)
        for c in cases:
            print(f"  {load:32s} N={c.n_robots:5d} E={c.n_worlds:4d} {c.name:44s} "
                  f"{np.median(c.rates):12,.0f} agent-steps/s")
        for r in ratios(cases, load):
            print(f"  {load}, N={r['n_robots']} E={r['n_worlds']}: measured / 1 thread "
                  f"{r['measured_over_one']:.2f}x, measured / fixed {r['measured_over_fixed']:.2f}x, "
                  f"fixed / 1 thread {r['fixed_over_one']:.2f}x")
    if args.train_load:
        t = train_under_load(k)
        print(f"train.py 1 M robot-steps: quiet {t['quiet']:.1f} s, loaded {t['loaded']:.1f} s, "
              f"{t['ratio']:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
