"""Simulation throughput of two peer multi-agent environments, measured on the CPU.

The figure of merit is *agent-steps per second*: one agent advanced by one environment step counts as one
agent-step, so an environment with ``N`` agents and ``E`` parallel copies that does ``S`` steps in ``T``
seconds scores ``E * N * S / T``.  Our own benchmark imports this module and prints its numbers as ratios
against these peers, measured in the same process run on the same machine.

Peers measured:

* ``bench_mpe2``: MPE2's ``simple_spread`` as a PettingZoo ``ParallelEnv`` with continuous actions
  (under the installed version's name, :data:`MPE2_SPREAD`: ``simple_spread_v3`` up to mpe2 1.1,
  ``simple_spread_v4`` from mpe2 1.2, the same scenario),
  stepped exactly as a user would (``env.step(actions_dict)``), with uniform random actions drawn from
  each agent's ``Box`` bounds by a seeded ``numpy.random.Generator`` (pre-generated, so that sampling is
  not timed), resetting when all agents are done.  ``max_cycles`` is set so high that resets are rare.
* ``bench_vmas``: a VMAS scenario on ``device="cpu"`` with ``num_envs`` vectorised copies, stepped with
  ``env.step(actions)`` on pre-generated uniform random ``torch`` actions within each agent's action-space
  bounds; sub-environments that report done are reset with ``env.reset_at``.  Unless a scenario is named,
  the first of ``VMAS_SCENARIOS`` that builds and steps with ``n_agents`` agents is used; the choice is in
  the result's ``"scenario"`` and ``"name"``.

Each benchmark warms up briefly, then steps for about ``seconds`` wall-clock seconds timed with
``time.perf_counter``.  Rendering is off.  If a peer is not importable the function warns and returns
``None``; :func:`missing_peers` says beforehand which peers cannot run and why (``bench_step.py``
stops on it unless ``--allow-missing-peers``).  Both peers come with the ``bench`` extra::

    pip install 'swarm_env[bench]'      # mpe2 and vmas (pyproject.toml names the measured versions)

Run ``python benchmarks/peers.py`` to print a table of MPE2 (E = 1) and VMAS (E = 1 and E = 1024).
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import sys
import time
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np

# VMAS scenarios tried in this order; each must accept an ``n_agents`` keyword.
VMAS_SCENARIOS: tuple[str, ...] = ("dispersion", "navigation", "flocking", "simple_spread")
#: the module names of mpe2's simple_spread, tried in this order (mpe2 1.2 renamed v3 to v4)
MPE2_SPREAD: tuple[str, ...] = ("simple_spread_v4", "simple_spread_v3")

_ACTION_BLOCK = 64  # pre-generated random action steps, cycled through while timing
_VMAS_BUFFER_FLOATS = 1 << 22  # cap on the pre-generated VMAS action buffer (16 MiB of float32)
_WARMUP_STEPS = 3


def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def _timed_loop(step: Callable[[int], None], seconds: float) -> tuple[int, float]:
    """Warm up, then call ``step(i)`` for about ``seconds``; return (timed steps, elapsed seconds)."""
    warmup_s = min(1.0, 0.1 * seconds)
    i = 0
    t0 = time.perf_counter()
    while i < _WARMUP_STEPS or time.perf_counter() - t0 < warmup_s:
        step(i)
        i += 1
    n = 0
    t0 = time.perf_counter()
    elapsed = 0.0
    while n == 0 or elapsed < seconds:
        step(i + n)
        n += 1
        elapsed = time.perf_counter() - t0
    return n, elapsed


Stepper = tuple[Callable[[int], None], Callable[[], Any], dict]


class PeerMissing(ImportError):
    """A peer that cannot run here; the message names it and says why."""


def mpe2_spread() -> tuple[Any, str]:
    """``(module, name)``: mpe2's simple_spread under the first of :data:`MPE2_SPREAD` that the
    installed mpe2 has. Raises :class:`PeerMissing` naming mpe2 (and its version and the
    names tried) when mpe2 is not importable or has none of them."""
    try:
        import mpe2  # noqa: F401
    except ImportError as exc:
        raise PeerMissing(f"mpe2: cannot import mpe2 ({exc}); pip install 'swarm_env[bench]'") from None
    for name in MPE2_SPREAD:
        try:
            return importlib.import_module(f"mpe2.{name}"), name
        except ModuleNotFoundError as exc:
            if exc.name != f"mpe2.{name}":  # the module is there but cannot be imported
                raise PeerMissing(f"mpe2 {_version('mpe2')}: mpe2.{name} does not import ({exc})") from None
    raise PeerMissing(f"mpe2 {_version('mpe2')}: has none of {', '.join(f'mpe2.{n}' for n in MPE2_SPREAD)}")


def missing_peers(vmas: bool = True) -> dict[str, str]:
    """The peers that cannot run here, each with why (``{}`` when all can): ``"mpe2"``
    (:func:`mpe2_spread`) and, with ``vmas``, ``"vmas"`` (vmas and torch importable)."""
    missing = {}
    try:
        mpe2_spread()
    except PeerMissing as exc:
        missing["mpe2"] = str(exc)
    if vmas:
        try:
            import torch  # noqa: F401
            import vmas as vmas_module  # noqa: F401
        except ImportError as exc:
            missing["vmas"] = f"vmas: cannot import vmas/torch ({exc}); pip install 'swarm_env[bench]'"
    return missing


def installed_versions() -> dict[str, str]:
    """The versions of the peers' distributions found here (``mpe2``, ``vmas``, ``torch``)
    and, with mpe2, ``mpe2_scenario``: the simple_spread name it has."""
    found = {dist: version for dist in ("mpe2", "vmas", "torch") if (version := _version(dist)) != "unknown"}
    try:
        found["mpe2_scenario"] = mpe2_spread()[1]
    except PeerMissing:
        pass
    return found


def mpe2_stepper(n_agents: int = 21, seed: int = 0) -> Stepper | None:
    """MPE2's simple_spread (:func:`mpe2_spread`) ready to step: ``(step(i), close(), meta)``,
    or ``None`` (with a warning) when it cannot be found."""
    try:
        spread, spread_name = mpe2_spread()
    except PeerMissing as exc:
        warnings.warn(f"mpe2 benchmark skipped: {exc}", stacklevel=2)
        return None

    env = spread.parallel_env(N=n_agents, continuous_actions=True, max_cycles=100_000)
    env.reset(seed=seed)
    agents = list(env.possible_agents)
    rng = np.random.default_rng(seed)
    per_agent = {}
    for agent in agents:
        space = env.action_space(agent)
        draws = rng.uniform(space.low, space.high, size=(_ACTION_BLOCK, *space.shape))
        per_agent[agent] = draws.astype(space.dtype)
    blocks = [{agent: per_agent[agent][k] for agent in agents} for k in range(_ACTION_BLOCK)]
    meta = {"name": f"mpe2 {spread_name}", "n_agents": n_agents, "n_envs": 1, "version": _version("mpe2"),
            "resets": 0}

    def step(i: int) -> None:
        env.step(blocks[i % _ACTION_BLOCK])
        if not env.agents:
            env.reset()
            meta["resets"] += 1

    return step, env.close, meta


def bench_mpe2(n_agents: int = 21, seconds: float = 5.0, seed: int = 0) -> dict | None:
    """Agent-steps/s of MPE2's simple_spread (ParallelEnv, continuous actions) with ``n_agents``."""
    made = mpe2_stepper(n_agents, seed)
    if made is None:
        return None
    step, close, meta = made
    try:
        steps, elapsed = _timed_loop(step, seconds)
    finally:
        close()
    return {**meta, "agent_steps_per_s": n_agents * steps / elapsed, "steps": steps, "seconds": elapsed}


def _make_vmas(vmas: Any, scenario: str | None, n_agents: int, num_envs: int, seed: int) -> tuple[Any, str]:
    candidates = (scenario,) if scenario is not None else VMAS_SCENARIOS
    errors = []
    for name in candidates:
        try:
            env = vmas.make_env(
                name, num_envs=num_envs, device="cpu", continuous_actions=True, seed=seed, n_agents=n_agents
            )
            env.reset()
            env.step(env.get_random_actions())
            if len(env.agents) != n_agents:
                raise ValueError(f"built {len(env.agents)} agents, asked for {n_agents}")
            env.reset()
            return env, name
        except Exception as exc:  # any failure means: try the next scenario
            errors.append(f"{name}: {exc!r}")
    raise RuntimeError(f"no VMAS scenario ran with n_agents={n_agents}: " + "; ".join(errors))


def vmas_stepper(n_agents: int = 21, num_envs: int = 1, seed: int = 0, *, scenario: str | None = None,
                 torch_threads: int | None = None) -> Stepper | None:
    """A VMAS scenario on the CPU ready to step: ``(step(i), threads(), meta)``, or ``None``
    (with a warning) when vmas or torch is not importable. ``threads()`` sets torch's
    intra-op thread count to ``torch_threads`` (``None``: leave it) and returns the old one;
    call it before timing ``step`` and restore afterwards."""
    try:
        import torch
        import vmas
    except ImportError as exc:
        warnings.warn(f"vmas benchmark skipped: cannot import vmas/torch ({exc})", stacklevel=2)
        return None

    def threads() -> int:
        old = torch.get_num_threads()
        if torch_threads is not None:
            torch.set_num_threads(torch_threads)
        return old

    old = threads()
    try:
        torch.manual_seed(seed)
        env, scenario = _make_vmas(vmas, scenario, n_agents, num_envs, seed)
        gen = torch.Generator().manual_seed(seed)
        spaces = [env.get_agent_action_space(agent) for agent in env.agents]
        dims = [int(np.prod(space.shape)) for space in spaces]
        block = max(1, min(_ACTION_BLOCK, _VMAS_BUFFER_FLOATS // (num_envs * sum(dims))))
        per_agent = []
        for space in spaces:
            low = torch.as_tensor(space.low, dtype=torch.float32)
            high = torch.as_tensor(space.high, dtype=torch.float32)
            u = torch.rand((block, num_envs, *space.shape), generator=gen)
            per_agent.append(low + (high - low) * u)
        blocks = [[a[k] for a in per_agent] for k in range(block)]
        meta = {"name": f"vmas {scenario}", "scenario": scenario, "n_agents": n_agents, "n_envs": num_envs,
                "version": _version("vmas"), "torch_version": torch.__version__,
                "torch_threads": torch.get_num_threads(), "resets": 0}
    finally:
        torch.set_num_threads(old)

    def step(i: int) -> None:
        _, _, dones, _ = env.step(blocks[i % block])
        if dones.any():
            for idx in dones.nonzero().flatten().tolist():
                env.reset_at(idx)
                meta["resets"] += 1

    return step, threads, meta


def bench_vmas(
    n_agents: int = 21,
    num_envs: int = 1,
    seconds: float = 5.0,
    seed: int = 0,
    *,
    scenario: str | None = None,
    torch_threads: int | None = None,
) -> dict | None:
    """Agent-steps/s of a VMAS scenario on the CPU with ``num_envs`` vectorised copies of ``n_agents``.

    ``scenario=None`` picks the first of ``VMAS_SCENARIOS`` that runs.  ``torch_threads`` sets torch's
    intra-op thread count for the measurement only (``None``: leave torch's default); it is restored after.
    """
    made = vmas_stepper(n_agents, num_envs, seed, scenario=scenario, torch_threads=torch_threads)
    if made is None:
        return None
    step, threads, meta = made
    import torch

    old = threads()
    try:
        steps, elapsed = _timed_loop(step, seconds)
    finally:
        torch.set_num_threads(old)
    return {**meta, "agent_steps_per_s": num_envs * n_agents * steps / elapsed, "steps": steps,
            "seconds": elapsed}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], allow_abbrev=False)
    parser.add_argument("--n-agents", type=int, default=21)
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--torch-threads", type=int, default=None, help="torch threads for VMAS (default: torch's)"
    )
    parser.add_argument("--allow-missing-peers", action="store_true",
                        help="measure the peers that are installed (default: a missing peer is an error, "
                             "exit status 1)")
    args = parser.parse_args(argv)
    missing = missing_peers()
    if missing and not args.allow_missing_peers:
        report_missing("peers.py", missing)
        return 1

    results = [
        bench_mpe2(args.n_agents, args.seconds, args.seed),
        bench_vmas(args.n_agents, 1, args.seconds, args.seed, torch_threads=args.torch_threads),
        bench_vmas(args.n_agents, 1024, args.seconds, args.seed, torch_threads=args.torch_threads),
    ]
    columns = [  # (header, result key, alignment and width, value format)
        ("peer", "name", "<26", ""),
        ("version", "version", ">8", ""),
        ("N", "n_agents", ">4", ""),
        ("E", "n_envs", ">5", ""),
        ("threads", "torch_threads", ">7", ""),
        ("steps", "steps", ">7", ""),
        ("seconds", "seconds", ">8", ".2f"),
        ("agent-steps/s", "agent_steps_per_s", ">14", ",.0f"),
    ]
    header = " ".join(f"{title:{width}}" for title, _, width, _ in columns)
    print(header)
    print("-" * len(header))
    for r in results:
        if r is None:
            continue
        cells = [format(r[key], fmt) if key in r else "-" for _, key, _, fmt in columns]
        print(" ".join(f"{cell:{width}}" for cell, (_, _, width, _) in zip(cells, columns, strict=True)))
    for reason in missing.values():
        print(f"not measured (--allow-missing-peers): {reason}")
    return 0


def report_missing(prog: str, missing: dict[str, str]) -> None:
    """One line on stderr per missing peer, naming it and why, and how to go on."""
    for reason in missing.values():
        sys.stderr.write(f"{prog}: error: missing peer {reason}\n")
    sys.stderr.write(f"{prog}: install the peers (pip install 'swarm_env[bench]') or pass "
                     "--allow-missing-peers to measure without them\n")


if __name__ == "__main__":
    raise SystemExit(main())
