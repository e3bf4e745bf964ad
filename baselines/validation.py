"""Evaluation while training, on the protocol's validation seeds; progress lines.

Backend-neutral: a :class:`Validator` takes the training run's environment options and
scores any policy with ``predict`` (:func:`baselines.evaluation.evaluate`, deterministic
actions) on ``K`` worlds seeded with ``baselines.protocol.seeds("validation", K)``, in an
evaluation environment of its own: the training options with the episode length
``episode_seconds`` (default: the training episodes' length). It never touches the
training environment or any generator of the training run, so a run with evaluation trains
bit for bit as one without (``tests/test_train_seeds.py`` checks the weights).

What is kept per evaluation (:data:`OUTCOMES` plus the scenario's own, from
:func:`baselines.evaluation.scenario_metrics`): every seed's value and the mean over the
seeds; for times that may never come (``convergence_time``, ``arrival_time``: ``null``
where they did not) the mean is the restricted mean at the horizon
(:func:`baselines.stats.restricted_mean`: "never" counts as the episode's length), and
``settled`` is 1 on a seed whose every ``e_δ`` came within the tolerance for good.

The analytic reference (:class:`baselines.reference.ReferencePolicy`, the paper's PD or
DPD with the scenario's terms) is scored once per run on the same seeds and options.

The primary outcome (:func:`primary_metric`) is fixed in advance per scenario: the fraction
of edges within 10 % of δ (formation, aggregation), the robots in the goal at the end
(obstacles), the followers' centroid distance to the leader, time mean (leader). The
best-on-validation model is the one with the best mean of it (strictly better than every
earlier evaluation: a tie keeps the earlier model).
"""

from __future__ import annotations

import math
import sys
import time
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np

from .protocol import seeds as split_seeds

__all__ = ["OUTCOMES", "TIMES", "primary_metric", "default_eval_every", "validation_options", "Validator",
           "ProgressLines", "format_duration"]

#: the outcomes kept per evaluation, where the evaluation defines them (the scenario's own
#: outcomes are added by :func:`baselines.evaluation.scenario_metrics`)
OUTCOMES = ("edge_fraction_within_10pct", "edge_error_mean", "settled", "convergence_time", "collisions",
            "contact_time", "overlap_max", "slip_fraction", "effort", "episode_return")
#: times that may never come: their mean is the restricted mean at the horizon
TIMES = ("convergence_time", "arrival_time")


def primary_metric(options: dict[str, Any]) -> tuple[str, str, int]:
    """The outcome that picks the best-on-validation model: ``(metric, label, better)``,
    ``better`` 1 where higher is better, -1 where lower is. Fixed per scenario, the same at
    both action levels (an outcome, not the torque level's tracking error)."""
    scenario = options.get("scenario", "formation")
    if scenario == "obstacles":
        return "goal_reached_fraction", "robots in the goal at the end", 1
    if scenario == "leader":
        return "leader_distance_mean", "followers' centroid to the leader, time mean [m]", -1
    return "edge_fraction_within_10pct", "edges within 10 % of δ", 1


def default_eval_every(total: int) -> int:
    """Ten evaluations in a run of ``total`` robot-steps (one more before the first step)."""
    return max(1, int(total) // 10)


def validation_options(options: dict[str, Any], episode_seconds: float | None = None) -> dict[str, Any]:
    """The evaluation environment: the training options, with the episode length
    ``episode_seconds`` where given."""
    opts = dict(options)
    if episode_seconds is not None:
        opts["episode_seconds"] = float(episode_seconds)
        opts.pop("max_cycles", None)
    return opts


class Validator:
    """Scores policies on the validation seeds of one training run.

    Args:
        options: the training environment's options.
        n_seeds: ``K``, the validation seeds ``protocol.seeds("validation", K)``.
        episode_seconds: the evaluation episodes' length (default: the training episodes').
        reference: the reference's scores from an earlier part of the same run (a resumed
            run), as :meth:`describe` wrote them; computed here when ``None``.
    """

    def __init__(self, options: dict[str, Any], n_seeds: int, episode_seconds: float | None = None,
                 reference: dict[str, Any] | None = None):
        from swarm_env.config import make_task

        from .evaluation import scenario_metrics

        self.train_task = make_task(**options)
        self.options = validation_options(options, episode_seconds)
        self.task = make_task(**self.options)
        self.seeds = split_seeds("validation", int(n_seeds))
        self.metric, self.label, self.better = primary_metric(self.options)
        keys = list(OUTCOMES) + [k for k in scenario_metrics(self.task) if k not in OUTCOMES]
        self.keys = tuple(keys)
        if reference is None or self.metric not in (reference.get("values") or {}):
            from .reference import ReferencePolicy

            reference = self.score(ReferencePolicy(self.task))
        self.reference = reference

    @property
    def episode_seconds(self) -> float:
        return float(self.task.episode_seconds)

    def score(self, policy: Any) -> dict[str, dict[str, Any]]:
        """``{"mean": {metric: v}, "values": {metric: [one per seed]}}`` of ``policy``."""
        from .evaluation import evaluate
        from .stats import restricted_mean

        res = evaluate(policy, self.task, self.seeds)
        m = res.metrics
        values: dict[str, list[float]] = {}
        for key in self.keys:
            if key == "settled":
                values[key] = [float(math.isfinite(t)) for t in m["convergence_time"]]
            elif key in m:
                values[key] = [float(v) for v in m[key]]
        mean: dict[str, float] = {}
        for key, vals in values.items():
            if key in TIMES:
                mean[key] = restricted_mean(vals, self.episode_seconds).value
            else:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)  # every seed undefined
                    mean[key] = float(np.nanmean(vals)) if vals else math.nan
        return {"mean": mean, "values": values}

    def row(self, policy: Any, timesteps: int, wall_s: float) -> dict[str, Any]:
        """One validation row of ``progress.json`` (``wall_s``: when the evaluation began)."""
        t0 = time.perf_counter()
        scores = self.score(policy)
        return {"timesteps": int(timesteps), "wall_s": float(wall_s), "eval_s": time.perf_counter() - t0,
                **scores}

    def value(self, row: dict[str, Any]) -> float:
        """The primary outcome's mean in ``row`` (a row or the reference's scores)."""
        return float(row["mean"].get(self.metric, math.nan))

    def improves(self, row: dict[str, Any], best: float | None) -> bool:
        """Whether ``row`` beats the best so far (``None``: nothing yet, any finite value does)."""
        v = self.value(row)
        if not math.isfinite(v):
            return False
        return best is None or not math.isfinite(best) or (v - best) * self.better > 0

    def describe(self) -> dict[str, Any]:
        """The validation part of ``progress.json`` without its rows, and of ``config.json``."""
        stage = "PD" if self.task.action_level == "torque" else "DPD"
        nav = "" if self.options.get("scenario", "formation") in ("formation", "aggregation") \
            else " with the scenario's terms"
        # gains of the env's own (a residual's base, e.g. the tuned DPD): not the paper's controller
        whose = "the env's" if self.options.get("dpd") or self.options.get("pd") else "paper's"
        return {"split": "validation", "seeds": list(self.seeds), "episode_seconds": self.episode_seconds,
                "train_episode_seconds": float(self.train_task.episode_seconds),
                "metric": self.metric, "label": self.label, "better": self.better,
                "reference_policy": f"{whose} {stage}{nav}", "reference": self.reference}

    def summary(self, row: dict[str, Any]) -> str:
        """``<label> 0.512 (reference 0.577)``: the primary outcome against the reference."""
        short = self.label.split(" [")[0].split(",")[0]
        return f"{short} {self.value(row):.3g} (reference {self.value(self.reference):.3g})"


def format_duration(seconds: float) -> str:
    """``1h02m``, ``4m05s``, ``12s``; ``?`` when unknown."""
    if not math.isfinite(seconds) or seconds < 0:
        return "?"
    s = int(round(seconds))
    if s >= 3600:
        return f"{s // 3600}h{s % 3600 // 60:02d}m"
    if s >= 60:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s}s"


class ProgressLines:
    """Lines of progress on stderr: at the start, at least every ``every_s`` seconds, after
    each evaluation and at the end; robot-steps of the whole run, robot-steps per second of
    this session, the ETA and the last evaluation against the reference.

    ``tick(steps)`` is cheap (a clock read) and writes a line only when ``every_s`` has
    passed since the last one; ``every_s = 0`` writes only the forced lines (start, each
    evaluation, end). ``prefix`` names the run (``seed 2``) in multi-seed runs."""

    def __init__(self, total: int, done: int = 0, every_s: float = 30.0, prefix: str = "",
                 write: Callable[[str], Any] | None = None, clock: Callable[[], float] = time.monotonic):
        self.total, self.start_steps, self.every_s = int(total), int(done), float(every_s)
        self.prefix = f"{prefix}: " if prefix else ""
        self.write = write if write is not None else sys.stderr.write
        self.clock = clock
        self.t0 = clock()
        self.last = self.t0
        self.last_eval: str | None = None

    def tick(self, steps: int) -> None:
        if self.every_s > 0 and self.clock() - self.last >= self.every_s:
            self.line(steps)

    def line(self, steps: int, note: str | None = None) -> None:
        now = self.clock()
        self.last = now
        rate = (steps - self.start_steps) / (now - self.t0) if now > self.t0 else math.nan
        left = (self.total - steps) / rate if rate and rate > 0 and math.isfinite(rate) else math.nan
        pct = 100.0 * steps / max(self.total, 1)
        text = (f"[train] {self.prefix}{steps:>11,d}/{self.total:,d} robot-steps ({pct:5.1f} %), "
                f"{rate:,.0f} steps/s, {format_duration(now - self.t0)} elapsed, ETA "
                f"{format_duration(max(left, 0.0)) if steps < self.total else '0s'}")
        if self.last_eval is not None:
            text += f"; validation {self.last_eval}"
        if note:
            text += f"; {note}"
        self.write(text + "\n")
