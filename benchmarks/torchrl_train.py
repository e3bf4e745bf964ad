"""MAPPO on TorchRL: robot-steps per second of a training run, before and after the batched env.

Both runs train the shipped torque section of ``baselines/configs/torchrl_mappo.yaml`` (the
formation scenario, 21 robots, its env options and hyperparameters: batches of 1,000 env
steps, 4 epochs of minibatches of 250) through :func:`baselines.torchrl_backend.train`,
updates included, and differ only in the env:

* ``PettingZooWrapper, 1 world`` (before): one :func:`swarm_env.parallel_env` through
  TorchRL's ``PettingZooWrapper`` (``make_torchrl_env(..., wrapper=True)``, ``n_worlds``
  null), the backend's env until ``baselines/torchrl_batched.py``;
* ``SwarmTorchRLEnv, E worlds`` (after): the config's ``n_worlds`` worlds of the batched
  engine in one call per step (the same batch of 1,000 env steps, 50 of each of 20 worlds).

The rate is the robot-steps (env steps x 21 robots) between the end of the first batch
(numba's and torch's warm-up) and the end of the last, over the wall time between them, and
over the process's CPU time (all its threads), which a busy machine disturbs less. The runs
alternate, ``--rounds`` times each, so that they share the machine's load.
Torch runs on 1 thread (``--torch-threads``), numba on its default thread count. The
machine, the thread counts and the load average before and after each run are printed
with the figures. Usage::

    python benchmarks/torchrl_train.py [--batches 4] [--after-batches 40] [--worlds 20 50] \
        [--rounds 1] [--json out.json]

(``--worlds``: the batched run on each of these world counts instead of the config's.)
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import io
import os
import re
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from benchmarks.bench_step import machine  # noqa: E402
from swarm_env import strict_json  # noqa: E402

_LINE = re.compile(r"\[train\]\s+([\d,]+)/[\d,]+ robot-steps")


class _Stamped(io.TextIOBase):
    """stderr that also keeps ``(perf_counter, process_time, robot-steps)`` of each progress line."""

    def __init__(self, inner):
        self.inner, self.marks = inner, []

    def write(self, s):
        m = _LINE.search(s)
        if m:
            self.marks.append((time.perf_counter(), time.process_time(), int(m.group(1).replace(",", ""))))
        return self.inner.write(s)

    def flush(self):
        self.inner.flush()


def time_run(path: str, batches: int, torch_threads: int, n_worlds: int | None = None) -> dict:
    """Train ``batches`` batches on ``path`` ("wrapper" or "batched", on ``n_worlds`` worlds
    or the config's); the rate after the first."""
    import baselines.training as training
    from baselines import torchrl_backend as tb

    section = training.load_config("torchrl_mappo", "torque")
    options = dict(section.get("env") or {})
    cfg = tb.TorchRLConfig.from_section(section, "torchrl_mappo.yaml")
    make = tb.make_torchrl_env
    if path == "wrapper":
        cfg = dataclasses.replace(cfg, n_worlds=None)
        tb.make_torchrl_env = functools.partial(make, wrapper=True)
    elif n_worlds is not None:
        cfg = dataclasses.replace(cfg, n_worlds=n_worlds)

    def no_reference(*args, **kwargs):  # the run's closing evaluation is not training
        raise ImportError("benchmark: the reference's scores are skipped")

    reference = training.reference_scores
    training.reference_scores = no_reference
    stamped, stderr = _Stamped(sys.stderr), sys.stderr
    sys.stderr = stamped
    n = 21
    load0 = os.getloadavg()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            tb.train("mappo", options, batches * cfg.frames_per_batch * n, Path(tmp) / "run", cfg=cfg,
                     torch_threads=torch_threads, log_every_s=0.0, checkpoint_every=10**12)
    finally:
        sys.stderr = stderr
        tb.make_torchrl_env = make
        training.reference_scores = reference
    load1 = os.getloadavg()
    (t0, c0, s0), (t1, c1, s1) = stamped.marks[0], stamped.marks[-1]
    return {"path": path, "n_worlds": cfg.n_worlds or 1, "batches": batches, "robot_steps_timed": s1 - s0,
            "seconds_timed": t1 - t0, "robot_steps_per_s": (s1 - s0) / (t1 - t0),
            "cpu_seconds_timed": c1 - c0, "robot_steps_per_cpu_s": (s1 - s0) / (c1 - c0),
            "load_before": [round(x, 2) for x in load0], "load_after": [round(x, 2) for x in load1]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batches", type=int, default=4, help="batches of the PettingZooWrapper run (>= 2)")
    ap.add_argument("--after-batches", type=int, default=40, help="batches of the batched run (>= 2)")
    ap.add_argument("--worlds", type=int, nargs="*", default=None,
                    help="world counts of the batched runs (default: the config's n_worlds)")
    ap.add_argument("--rounds", type=int, default=1, help="alternations of the runs")
    ap.add_argument("--torch-threads", type=int, default=1)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    import numba
    import torch

    torch.set_num_threads(args.torch_threads)
    m = machine()
    print(f"machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, numba {m['numba']} "
          f"({numba.get_num_threads()} threads), torch {torch.__version__} "
          f"({args.torch_threads} thread(s))")
    rows = []
    for _ in range(max(1, args.rounds)):
        rows.append(time_run("wrapper", max(2, args.batches), args.torch_threads))
        rows += [time_run("batched", max(2, args.after_batches), args.torch_threads, w)
                 for w in args.worlds or [None]]
    names = {"wrapper": "PettingZooWrapper, 1 world (before)",
             "batched": "SwarmTorchRLEnv, {} worlds (after)"}
    print("\nMAPPO, torchrl_mappo.yaml torque, 21 robots, batches of 1,000 env steps, updates included")
    print(f"| {'env':38s} | {'robot-steps timed':>17s} | {'wall s':>6s} | {'robot-steps/s':>13s} "
          f"| {'per CPU-s':>9s} | load avg (1 min) |")
    print(f"|{'-' * 40}|{'-' * 19}|{'-' * 8}|{'-' * 15}|{'-' * 11}|{'-' * 18}|")
    for r in rows:
        print(f"| {names[r['path']].format(r['n_worlds']):38s} | {r['robot_steps_timed']:17,d} | "
              f"{r['seconds_timed']:6.1f} | {r['robot_steps_per_s']:13,.0f} | "
              f"{r['robot_steps_per_cpu_s']:9,.0f} | "
              f"{r['load_before'][0]:5.2f} -> {r['load_after'][0]:5.2f} |")
    before = [r for r in rows if r["path"] == "wrapper"]
    for w in sorted({r["n_worlds"] for r in rows if r["path"] == "batched"}):
        after = [r for r in rows if r["path"] == "batched" and r["n_worlds"] == w]
        for key, what in (("robot_steps_per_s", "wall"), ("robot_steps_per_cpu_s", "CPU")):
            ratio = np.median([r[key] for r in after]) / np.median([r[key] for r in before])
            print(f"speed-up on {w} worlds ({what} time, medians): {ratio:.1f}x")
    if args.json is not None:
        args.json.write_text(strict_json.dumps({"machine": m, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
