"""Throughput of swarm_env in agent-steps per second, beside its peers on the same machine.

An *agent-step* is one robot advanced by one control period (10 ms) with all its physics
substeps (RK4 of eq. 26), sensing and the reference controller. Measured here:

* ``core``: :class:`swarm_env.batched.BatchedSwarm` stepping ``E`` worlds of ``N`` robots at
  action level "torque" (the DPD runs inside, the reference PD acts on the observations),
  per-step infos off, for N ∈ {21, 100, 1000, 10000} at E = 1 and E ∈ {1, 64, 256, 1024} at
  N = 21, with the cost exponents fitted on a log-log scale;
* ``parallel_env``: the PettingZoo ParallelEnv with N = 21 and random actions, stepped
  through the dict API exactly as a user calls it (infos on);
* ``sb3 rollout``: stable-baselines3 PPO's ``collect_rollouts`` through
  :class:`swarm_env.vec_env.SwarmVecEnv`, E × N = 64 × 21 (policy inference included);
* peers, when the ``bench`` extra is installed: mpe2's ``simple_spread_v3`` (N = 21,
  continuous actions) and VMAS on the CPU (``dispersion``, N = 21, E = 1 and 1024), in the
  same process run; the table ends with the ratios the project targets.

Peak memory is the peak of Python/numpy allocations traced by ``tracemalloc`` over two
steps after the timed ones (tracing is kept out of the timing). Usage::

    python benchmarks/bench_step.py [--seconds 3] [--quick] [--no-peers] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import swarm_env as se  # noqa: E402
from baselines.reference import ReferencePolicy  # noqa: E402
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
            "numpy": np.__version__, "platform": platform.platform()}


def _timed(step, seconds: float, min_steps: int = 3) -> tuple[int, float, int]:
    """Steps/time of ``step`` over about ``seconds``, then the traced peak memory of a few
    more steps (tracemalloc slows allocation-heavy code, so it is kept out of the timing)."""
    step()  # warm-up
    t0 = time.perf_counter()
    n = 0
    while n < min_steps or time.perf_counter() - t0 < seconds:
        step()
        n += 1
    dt = time.perf_counter() - t0
    tracemalloc.start()
    for _ in range(2):
        step()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return n, dt, peak


def bench_core(n_robots: int, n_worlds: int, seconds: float) -> dict:
    radius = 1.5 * np.sqrt(n_robots / 21.0)  # keep the formation scenario's density
    task = se.make_task(n_robots=n_robots, init_radius=radius, max_cycles=10**9)
    world = BatchedSwarm(task, n_worlds)
    from gymnasium.utils import seeding

    rngs = [seeding.np_random(w)[0] for w in range(n_worlds)]
    state = {"obs": world.reset(rngs)}
    pol = ReferencePolicy(task)

    def step():
        a = pol.act(state["obs"])
        state["obs"] = world.step(a).obs

    n, dt, peak = _timed(step, seconds)
    return {"name": "swarm_env core (reference controller)", "n_robots": n_robots, "n_worlds": n_worlds,
            "agent_steps_per_s": n_robots * n_worlds * n / dt, "ms_per_step": 1e3 * dt / n,
            "peak_mb": peak / 2**20}


def bench_parallel_env(seconds: float, n_robots: int = 21) -> dict:
    env = se.parallel_env(n_robots=n_robots, max_cycles=10**9)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = [{a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.possible_agents} for _ in range(64)]
    k = {"i": 0}

    def step():
        env.step(acts[k["i"] % 64])
        k["i"] += 1

    n, dt, peak = _timed(step, seconds)
    return {"name": "swarm_env ParallelEnv (random actions, dict API)", "n_robots": n_robots, "n_worlds": 1,
            "agent_steps_per_s": n_robots * n / dt, "ms_per_step": 1e3 * dt / n, "peak_mb": peak / 2**20}


def bench_sb3_rollout(seconds: float, n_worlds: int = 64, n_robots: int = 21) -> dict | None:
    try:
        from stable_baselines3 import PPO
    except ImportError:
        return None
    from swarm_env.vec_env import SwarmVecEnv

    venv = SwarmVecEnv(n_worlds=n_worlds, n_robots=n_robots, max_cycles=10**9)
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=1024, device="cpu", seed=0)
    _, callback = model._setup_learn(10**9, None, True, "bench", False)
    callback.on_training_start(locals(), globals())

    def step():
        model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=model.n_steps)

    n, dt, peak = _timed(step, seconds, min_steps=2)
    steps = n * model.n_steps * venv.num_envs
    return {"name": "SB3 PPO collect_rollouts via SwarmVecEnv", "n_robots": n_robots, "n_worlds": n_worlds,
            "agent_steps_per_s": steps / dt, "ms_per_step": 1e3 * dt / (n * model.n_steps),
            "peak_mb": peak / 2**20}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=3.0, help="timed seconds per row")
    ap.add_argument("--quick", action="store_true", help="skip N = 10000 and E = 1024")
    ap.add_argument("--no-peers", action="store_true", help="do not run mpe2 / VMAS even if installed")
    ap.add_argument("--json", type=Path, default=None, help="also write the rows as JSON")
    args = ap.parse_args(argv)
    rows = []
    m = machine()
    print(f"machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, numpy {m['numpy']}")
    def add(row):
        if row:
            rows.append(row)
            sys.stderr.write(f"  measured {row['name']} N={row['n_robots']} E={row['n_worlds']}: "
                             f"{row['agent_steps_per_s']:,.0f} agent-steps/s\n")

    sizes = [21, 100, 1000] + ([] if args.quick else [10000])
    for n in sizes:
        add(bench_core(n, 1, args.seconds))
    for e in [64, 256] + ([] if args.quick else [1024]):
        add(bench_core(21, e, args.seconds))
    add(bench_parallel_env(args.seconds))
    add(bench_sb3_rollout(args.seconds))
    peers = {}
    if not args.no_peers:
        from benchmarks import peers as pb

        peers["mpe2"] = pb.bench_mpe2(21, seconds=args.seconds)
        peers["vmas_1"] = pb.bench_vmas(21, num_envs=1, seconds=args.seconds, torch_threads=1)
        if not args.quick:
            peers["vmas_1024"] = max(
                (pb.bench_vmas(21, num_envs=1024, seconds=args.seconds, torch_threads=t) for t in (1, 2)),
                key=lambda d: d["agent_steps_per_s"] if d else -1)
        for p in peers.values():
            if p:
                rows.append({"name": p["name"], "n_robots": p["n_agents"], "n_worlds": p["n_envs"],
                             "agent_steps_per_s": p["agent_steps_per_s"],
                             "ms_per_step": 1e3 * p["seconds"] / p["steps"], "peak_mb": float("nan")})
    print(f"\n| {'what':52s} | {'N':>6s} | {'E':>5s} | {'agent-steps/s':>14s} | {'ms/step':>8s} | peak MB |")
    print(f"|{'-' * 54}|{'-' * 8}|{'-' * 7}|{'-' * 16}|{'-' * 10}|---------|")
    for r in rows:
        print(f"| {r['name']:52s} | {r['n_robots']:6d} | {r['n_worlds']:5d} "
              f"| {r['agent_steps_per_s']:14,.0f} | {r['ms_per_step']:8.3f} | {r['peak_mb']:7.1f} |")

    def find(name, n, e):
        for r in rows:
            if r["name"].startswith(name) and r["n_robots"] == n and r["n_worlds"] == e:
                return r["agent_steps_per_s"]
        return None

    core = [r for r in rows if r["name"].startswith("swarm_env core")]
    for label, pick, size in [("N (E = 1)", lambda r: r["n_worlds"] == 1, "n_robots"),
                              ("E (N = 21)", lambda r: r["n_robots"] == 21, "n_worlds")]:
        pts = sorted({r[size]: r for r in core if pick(r)}.values(), key=lambda r: r[size])
        if len(pts) >= 3:
            x = np.log([r[size] for r in pts])
            y = np.log([r["ms_per_step"] for r in pts])
            slope = np.polyfit(x, y, 1)[0]
            tail = np.polyfit(x[-3:], y[-3:], 1)[0]
            print(f"cost per step ~ {label.split()[0]}^{slope:.2f} over {label} = "
                  f"{[r[size] for r in pts]} (largest three: ^{tail:.2f})")
    print("\ntargets (ratios on this machine, same process run):")
    pe = find("swarm_env ParallelEnv", 21, 1)
    if peers.get("mpe2"):
        print(f"  ParallelEnv N=21 / mpe2 simple_spread N=21: {pe / peers['mpe2']['agent_steps_per_s']:.1f}x "
              "(target >= 30x)")
    big = find("swarm_env core", 21, 1024)
    if big and peers.get("vmas_1024"):
        print(f"  core E=1024 x N=21 / VMAS best CPU E=1024 x N=21: "
              f"{big / peers['vmas_1024']['agent_steps_per_s']:.2f}x (target >= 2x)")
    huge = find("swarm_env core", 10000, 1)
    if huge:
        print(f"  core N=10000, E=1: {huge:,.0f} agent-steps/s (target >= 300,000)")
    if args.json:
        args.json.write_text(json.dumps({"machine": m, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
