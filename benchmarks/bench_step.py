"""Throughput of swarm_env in agent-steps per second, beside its peers in the same run.

An *agent-step* is one robot advanced by one control period (10 ms) with all its physics
substeps (RK4 of eq. 26), sensing and the reference controller. Measured here:

* ``core``: :class:`swarm_env.batched.BatchedSwarm` stepping ``E`` worlds of ``N`` robots at
  action level "torque" (the DPD runs inside, the reference PD acts on the observations),
  for N = 21 (the formation scenario) and N ∈ {100, 1000, 10000} at one robot per m², at
  E = 1, and E ∈ {1, 64, 256, 1024} at N = 21, with the cost exponents fitted on a log-log
  scale;
* ``ParallelEnv``: the PettingZoo env with N = 21, stepped through the dict API exactly as
  a user calls it (infos on), driven three ways (:data:`DRIVES`): random voltages (the
  wheels slip almost all the time: the worst case of the slip solve), the same with
  contacts and traction off (the paper's model, the physics of the engine issue), and
  the paper's PD acting on the observations;
* ``SwarmVecEnv``: the SB3 VecEnv, E = 1024 × N = 21, driven the same three ways;
* ``sb3 rollout``: PPO's ``collect_rollouts`` through the VecEnv, E × N = 64 × 21;
* ``numpy + cKDTree``: :mod:`benchmarks.numpy_reference`, the floor for one large world;
* peers, when the ``bench`` extra is installed: mpe2's ``simple_spread_v4`` (``_v3``
  before mpe2 1.2; N = 21, continuous actions) and VMAS on the CPU (``dispersion`` and
  ``flocking``, N = 21, E = 1024, the best of 1 and 2 torch threads), in the same process run;
* the cold compile time (a fresh numba cache) and the cached first step, each in a fresh
  process, and the peak resident memory that a world of 10,000 robots adds.

The kernel runs on numba's default thread count (the machine's cores); torch runs on 1
thread for the SB3 row. The table ends with the ratios the project targets. Usage::

    python benchmarks/bench_step.py [--seconds 3] [--quick] [--no-peers] [--allow-missing-peers] \
        [--json out.json]

A peer that is not installed (or not found under its installed version's name,
:func:`benchmarks.peers.missing_peers`) stops the bench before anything is timed: exit
status 1, the peer and the reason on stderr. ``--allow-missing-peers`` measures without it
and says so in the output (the missing peer, and "not measured" for its ratios);
``--no-peers`` leaves both peers out.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numba
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import swarm_env as se  # noqa: E402
from baselines.reference import ReferencePolicy  # noqa: E402
from swarm_env import strict_json  # noqa: E402
from swarm_env.batched import BatchedSwarm  # noqa: E402


def machine() -> dict[str, str]:
    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {"cpu": cpu, "cores": str(os.cpu_count()), "python": platform.python_version(),
            "numpy": np.__version__, "numba": numba.__version__,
            "numba_threads": str(numba.get_num_threads()),
            "platform": platform.platform()}


def _timed(step, seconds: float, min_steps: int = 3) -> tuple[int, float]:
    """Steps and seconds of ``step`` over about ``seconds`` (after one warm-up step)."""
    step()
    t0 = time.perf_counter()
    n = 0
    while n < min_steps or time.perf_counter() - t0 < seconds:
        step()
        n += 1
    return n, time.perf_counter() - t0


def _row(name: str, n_robots: int, n_worlds: int, n: int, dt: float, **extra) -> dict:
    return {"name": name, "n_robots": n_robots, "n_worlds": n_worlds,
            "agent_steps_per_s": n_robots * n_worlds * n / dt, "ms_per_step": 1e3 * dt / n, **extra}


def radius_for(n_robots: int) -> float:
    """The start disc: the formation scenario at N = 21, else one robot per m²."""
    return 1.5 if n_robots == 21 else float(np.sqrt(n_robots / np.pi))


@dataclass
class Case:
    """One thing to time: ``step(i)`` advances ``n_worlds`` worlds of ``n_robots`` by one
    period; ``enter()`` (if any) runs before each timed stretch and returns a function
    that undoes it (torch's thread count for VMAS)."""

    name: str
    n_robots: int
    n_worlds: int
    step: Callable[[], None]
    enter: Callable[[], Callable[[], None]] | None = None
    rates: list[float] = field(default_factory=list)  # agent-steps/s of each timed stretch

    def time(self, seconds: float) -> float:
        undo = self.enter() if self.enter else None
        try:
            n, dt = _timed(self.step, seconds)
        finally:
            if undo:
                undo()
        rate = self.n_robots * self.n_worlds * n / dt
        self.rates.append(rate)
        return rate

    def row(self) -> dict:
        rate = float(np.median(self.rates))
        return {"name": self.name, "n_robots": self.n_robots, "n_worlds": self.n_worlds,
                "agent_steps_per_s": rate, "ms_per_step": 1e3 * self.n_robots * self.n_worlds / rate,
                "rounds": [float(r) for r in self.rates]}


def interleaved(cases: list[Case], seconds: float, rounds: int, warm_s: float = 0.0) -> None:
    """Time ``cases`` in ``rounds`` rounds of ``seconds / rounds`` each, one case after the
    other within a round, so that the machine's drift (a shared VM: ±25 % over minutes)
    affects the cases of a round alike; each case's row is the median of its rounds. Each
    case first runs one step, or ``warm_s`` seconds untimed (its steady state, as a long run
    is: the measured thread counts time every count once at their start)."""
    for case in cases:
        undo = case.enter() if case.enter else None
        try:
            _timed(case.step, warm_s, min_steps=0) if warm_s > 0 else case.step()
        finally:
            if undo:
                undo()
    for _ in range(rounds):
        for case in cases:
            case.time(seconds / rounds)


def core_case(n_robots: int, n_worlds: int) -> Case:
    task = se.make_task(n_robots=n_robots, init_radius=radius_for(n_robots), max_cycles=10**9)
    world = BatchedSwarm(task, n_worlds)
    from gymnasium.utils import seeding

    rngs = [seeding.np_random(w)[0] for w in range(n_worlds)]
    state = {"obs": world.reset(rngs)}
    pol = ReferencePolicy(task)

    def step():
        a = pol.act(state["obs"])
        state["obs"] = world.step(a, info=False).obs

    return Case("swarm_env core (reference controller)", n_robots, n_worlds, step)


#: the three ways the env rows are driven: random voltages (every wheel slips, the worst
#: case for the slip solve), the same in the paper's model (contacts and traction off, the
#: physics of the engine issue), and the paper's PD through the observations
DRIVES = {
    "random actions": ({}, False),
    "random actions, paper's model": ({"contacts": False, "traction": False}, False),
    "reference PD actions": ({}, True),
}


def parallel_env_case(drive: str = "random actions", n_robots: int = 21) -> Case:
    options, reference = DRIVES[drive]
    env = se.parallel_env(n_robots=n_robots, max_cycles=10**9, **options)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = [{a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.possible_agents} for _ in range(64)]
    pol = ReferencePolicy(env.task) if reference else None
    k = {"i": 0, "obs": obs}

    def step():
        a = pol(k["obs"]) if reference else acts[k["i"] % 64]
        k["obs"] = env.step(a)[0]
        k["i"] += 1

    return Case(f"swarm_env ParallelEnv ({drive}, infos)", n_robots, 1, step)


def vec_env_case(drive: str = "random actions", n_worlds: int = 1024, n_robots: int = 21) -> Case | None:
    try:
        from swarm_env.vec_env import SwarmVecEnv
    except ImportError:
        return None
    options, reference = DRIVES[drive]
    venv = SwarmVecEnv(n_worlds=n_worlds, n_robots=n_robots, max_cycles=10**9, **options)
    venv.seed(0)
    obs = venv.reset()
    rng = np.random.default_rng(0)
    acts = [rng.uniform(-1, 1, (venv.num_envs, 2)).astype(np.float32) for _ in range(8)]
    pol = ReferencePolicy(venv.task) if reference else None
    k = {"i": 0, "obs": obs}

    def step():
        a = pol.act(k["obs"]) if reference else acts[k["i"] % 8]
        k["obs"] = venv.step(a)[0]
        k["i"] += 1

    return Case(f"swarm_env SwarmVecEnv ({drive})", n_robots, n_worlds, step)


def numpy_reference_case(n_robots: int = 10_000) -> Case:
    from benchmarks.numpy_reference import NumpyKDTreeSwarm

    sw = NumpyKDTreeSwarm(n_robots, radius_for(n_robots))
    return Case("numpy + cKDTree.query_pairs unicycles (floor)", n_robots, 1, sw.step)


def peer_case(made, label: str = "") -> Case | None:
    """A peer's stepper (:mod:`benchmarks.peers`) as a case."""
    if made is None:
        return None
    step, hook, meta = made
    k = {"i": 0}

    def stepped():
        step(k["i"])
        k["i"] += 1

    enter = None
    if "torch_threads" in meta:
        import torch

        def enter():
            old = hook()
            return lambda: torch.set_num_threads(old)

    return Case(f"{meta['name']}{label}", meta["n_agents"], meta["n_envs"], stepped, enter)


def bench_sb3_rollout(seconds: float, n_worlds: int = 64, n_robots: int = 21) -> dict | None:
    try:
        import torch
        from stable_baselines3 import PPO
    except ImportError:
        return None
    from swarm_env.vec_env import SwarmVecEnv

    torch.set_num_threads(1)
    venv = SwarmVecEnv(n_worlds=n_worlds, n_robots=n_robots, max_cycles=10**9)
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=1024, device="cpu", seed=0)
    _, callback = model._setup_learn(10**9, None, True, "bench", False)
    callback.on_training_start(locals(), globals())

    def step():
        model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=model.n_steps)

    n, dt = _timed(step, seconds, min_steps=2)
    return _row("SB3 PPO collect_rollouts via SwarmVecEnv (torch 1 thread)", n_robots, n_worlds,
                n * model.n_steps, dt)


_PROBE = """
import time, numpy as np
t0 = time.perf_counter()
import swarm_env as se
env = se.parallel_env()
env.reset(seed=0)
env.step({a: np.zeros(2) for a in env.agents})
print(time.perf_counter() - t0)
"""


def bench_compile() -> dict[str, float]:
    """Import + first reset and step in a fresh process: with an empty numba cache (cold
    compile) and again with the cache it left (cached first step) [s]."""
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for label in ("cold", "cached"):
            res = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True,
                                 cwd=ROOT, check=True, timeout=900)
            out[label] = float(res.stdout.strip().splitlines()[-1])
    return out


def _rss_kib(field: str) -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    raise RuntimeError(f"no {field} in /proc/self/status")


def memory_probe(n_robots: int = 10_000) -> float:
    """Peak resident memory [MiB] that one world of ``n_robots`` (reset and five steps)
    adds to a process in which everything is already compiled. numba allocates outside
    tracemalloc's view, so the kernel's own peak (VmHWM) is read, after resetting it to the
    current resident size (``/proc/self/clear_refs``, Linux)."""
    task = se.make_task(n_robots=200, init_radius=radius_for(200), max_cycles=10**9)
    world = BatchedSwarm(task, 1)
    world.reset([np.random.default_rng(0)])
    world.step(np.zeros((1, 200, 2)))
    del world
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")
    before = _rss_kib("VmRSS")
    task = se.make_task(n_robots=n_robots, init_radius=radius_for(n_robots), max_cycles=10**9)
    world = BatchedSwarm(task, 1)
    pol = ReferencePolicy(task)
    obs = world.reset([np.random.default_rng(0)])
    for _ in range(5):
        obs = world.step(pol.act(obs)).obs
    return (_rss_kib("VmHWM") - before) / 1024


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], allow_abbrev=False)
    ap.add_argument("--seconds", type=float, default=3.0, help="timed seconds per row (default 3)")
    ap.add_argument("--rounds", type=int, default=4,
                    help="rounds the targets' cases are interleaved in (default 4; --seconds in all)")
    ap.add_argument("--quick", action="store_true", help="skip N = 10000 and E = 1024")
    ap.add_argument("--no-peers", action="store_true", help="do not run mpe2 / VMAS even if installed")
    ap.add_argument("--allow-missing-peers", action="store_true",
                    help="measure without the peers that are not installed (default: a missing peer is an "
                         "error, exit status 1, before anything is timed)")
    ap.add_argument("--json", type=Path, default=None, help="also write the rows as JSON")
    ap.add_argument("--no-contended", action="store_true",
                    help="skip the thread modes, quiet and beside CPU-bound processes "
                         "(benchmarks/contended.py)")
    ap.add_argument("--train-load", action="store_true",
                    help="also time train.py (1 M robot-steps) quiet and beside CPU-bound processes (~2 min)")

    ap.add_argument("--memory-probe", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.memory_probe:
        print(memory_probe())
        return 0
    rows: list[dict] = []
    m = machine()
    print(f"machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, numpy {m['numpy']}, "
          f"numba {m['numba']} on {m['numba_threads']} threads")
    # ---- the peers: found under the installed versions' names; a missing one is an error
    pb, missing, peer_versions = None, {}, {}
    if not args.no_peers:
        from benchmarks import peers as pb

        missing = pb.missing_peers(vmas=not args.quick)  # --quick runs no VMAS case
        if missing and not args.allow_missing_peers:
            pb.report_missing("bench_step.py", missing)
            return 1
        peer_versions = pb.installed_versions()
        print("peers: " + ", ".join(f"{k} {v}" for k, v in peer_versions.items())
              + "".join(f"; not measured (--allow-missing-peers): {r}" for r in missing.values()))

    def add(row):
        if row:
            rows.append(row)
            sys.stderr.write(f"  measured {row['name']} N={row['n_robots']} E={row['n_worlds']}: "
                             f"{row['agent_steps_per_s']:,.0f} agent-steps/s\n")

    compile_s = bench_compile()
    sys.stderr.write(f"  compile: cold {compile_s['cold']:.1f} s, cached {compile_s['cached']:.2f} s\n")
    # how cost grows: one stretch each (N = 10,000 is in the last group below)
    for n, e in [(21, 1), (100, 1), (1000, 1), (21, 64), (21, 256)] + ([] if args.quick else [(21, 1024)]):
        case = core_case(n, e)
        case.step()
        case.time(args.seconds)
        add(case.row())
    add(bench_sb3_rollout(args.seconds))
    # the targets: each group's cases interleaved in rounds, the peers among them
    groups = [[parallel_env_case(drive) for drive in DRIVES]
              + ([peer_case(pb.mpe2_stepper(21))] if pb else [])]
    if not args.quick:
        groups.append([vec_env_case(drive) for drive in DRIVES]
                      + ([peer_case(pb.vmas_stepper(21, 1024, scenario=scen, torch_threads=t),
                                    f", {t} torch thread{'s' if t > 1 else ''}")
                          for scen in ("dispersion", "flocking") for t in (1, 2)] if pb else []))
        groups.append([core_case(10000, 1), numpy_reference_case()])
    timed: list[Case] = []
    for cases in groups:
        cases = [c for c in cases if c is not None]
        sys.stderr.write(f"  interleaving {len(cases)} cases in {args.rounds} rounds\n")
        interleaved(cases, args.seconds, args.rounds)
        for case in cases:
            add(case.row())
        timed += cases
    # the engine on a busy machine (benchmarks/contended.py): the thread modes, quiet and loaded
    threads_rows: list[dict] = []
    if not args.no_contended:
        from benchmarks import contended

        sizes = contended.SIZES if not args.quick else contended.SIZES[:3]
        k = os.cpu_count() or 2
        for load, procs in (("quiet", 0), (f"beside {k} CPU-bound processes", k)):
            cases = contended.thread_cases(Case, sizes)
            sys.stderr.write(f"  threads, {load}: interleaving {len(cases)} cases in {args.rounds} rounds\n")
            with contended.Load(procs):
                interleaved(cases, args.seconds, args.rounds, warm_s=contended.WARM_S)
            for case in cases:
                add(dict(case.row(), name=f"{case.name} ({load})"))
            threads_rows += contended.ratios(cases, load)
            del cases
    train_load = None
    if args.train_load:
        sys.stderr.write("  train.py, 1 M robot-steps, quiet and loaded\n")
        train_load = contended.train_under_load(os.cpu_count() or 2)
    memory = None
    if not args.quick:
        res = subprocess.run([sys.executable, __file__, "--memory-probe"], capture_output=True, text=True,
                             cwd=ROOT, check=True, timeout=900)
        memory = float(res.stdout.strip().splitlines()[-1])
    print(f"\n| {'what':58s} | {'N':>6s} | {'E':>5s} | {'agent-steps/s':>14s} | {'ms/step':>8s} |")
    print(f"|{'-' * 60}|{'-' * 8}|{'-' * 7}|{'-' * 16}|{'-' * 10}|")
    for r in rows:
        print(f"| {r['name']:58s} | {r['n_robots']:6d} | {r['n_worlds']:5d} "
              f"| {r['agent_steps_per_s']:14,.0f} | {r['ms_per_step']:8.3f} |")
    print(f"\ncompile: cold (empty numba cache) {compile_s['cold']:.1f} s; cached first step "
          f"(import, env, reset, step) {compile_s['cached']:.2f} s")

    core = [r for r in rows if r["name"].startswith("swarm_env core")]
    fits = {}
    for label, pick, size in [("N", lambda r: r["n_worlds"] == 1 and r["n_robots"] >= 100, "n_robots"),
                              ("E", lambda r: r["n_robots"] == 21, "n_worlds")]:
        pts = sorted((r for r in core if pick(r)), key=lambda r: r[size])
        if len(pts) >= 3:
            x = np.log([r[size] for r in pts])
            y = np.log([r["ms_per_step"] for r in pts])
            fits[label] = (np.polyfit(x, y, 1)[0], np.polyfit(x[-2:], y[-2:], 1)[0], [r[size] for r in pts])
            print(f"cost per step ~ {label}^{fits[label][0]:.2f} over {label} = {fits[label][2]} "
                  f"(largest two: ^{fits[label][1]:.2f})")
    if memory is not None:
        print(f"peak memory added by one world of 10,000 robots: {memory:.1f} MiB (target < 50 MiB)")
    print(f"\ntargets (ratios on this machine, cases interleaved in {args.rounds} rounds; median of the "
          "rounds' ratios, their range in brackets):")

    def rounds_of(prefix, n, e):
        for c in timed:
            if c.name.startswith(prefix) and c.n_robots == n and c.n_worlds == e:
                return np.array(c.rates)
        return None

    def ratio(ours, peer, what, target):
        if ours is None:
            return
        if peer is None:  # said, not dropped: --no-peers or --allow-missing-peers
            print(f"  {what}: not measured ({'--no-peers' if args.no_peers else 'peer missing'})")
            return
        r = ours / peer
        print(f"  {what}: {np.median(r):.2f}x [{r.min():.2f}-{r.max():.2f}] (target >= {target}x)")

    mpe = rounds_of("mpe2", 21, 1)
    for drive in DRIVES:
        ratio(rounds_of(f"swarm_env ParallelEnv ({drive},", 21, 1), mpe,
              f"ParallelEnv N=21 ({drive}) / mpe2 simple_spread N=21", 100)
    for scen in ("dispersion", "flocking"):
        threads = [rounds_of(f"vmas {scen}, {t} torch", 21, 1024) for t in (1, 2)]
        threads = [r for r in threads if r is not None]
        best = np.max(threads, axis=0) if threads else None  # the better thread count of each round
        for drive in DRIVES:
            ratio(rounds_of(f"swarm_env SwarmVecEnv ({drive})", 21, 1024), best,
                  f"SwarmVecEnv E=1024 x N=21 ({drive}) / VMAS {scen}, best of 1 and 2 torch threads", 4)
    ratio(rounds_of("swarm_env core", 10000, 1), rounds_of("numpy + cKDTree", 10000, 1),
          "core N=10000 / numpy + cKDTree floor N=10000", 1.0)
    if threads_rows:
        print("\nthe thread modes (SwarmVecEnv, zero actions; benchmarks/contended.py), median of the "
              "rounds' ratios [range]:")
        for r in threads_rows:
            lo, hi = r["range_measured_over_one"]
            flo, fhi = r["range_measured_over_fixed"]
            print(f"  {r['load']}, N={r['n_robots']} E={r['n_worlds']}: measured / 1 thread "
                  f"{r['measured_over_one']:.2f}x [{lo:.2f}-{hi:.2f}], measured / fixed "
                  f"{r['measured_over_fixed']:.2f}x [{flo:.2f}-{fhi:.2f}], fixed / 1 thread "
                  f"{r['fixed_over_one']:.2f}x")
        print("  (targets: beside the processes, measured >= 0.9x one thread; quiet, measured >= 0.95x "
              "fixed)")
    if train_load:
        print(f"\ntrain.py --timesteps 1000000: quiet {train_load['quiet']:.1f} s, beside "
              f"{os.cpu_count()} CPU-bound processes {train_load['loaded']:.1f} s: "
              f"{train_load['ratio']:.2f}x (target <= 2.5x)")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(strict_json.dumps({"machine": m, "peers": peer_versions,
                                                "missing_peers": missing, "rows": rows,
                                                "compile_s": compile_s, "threads": threads_rows,
                                                "train_under_load": train_load, "memory_mib_10000": memory,
                                                "exponents": {k: v[:2] for k, v in fits.items()}}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
