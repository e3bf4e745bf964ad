"""The benchmark protocol (``docs/benchmark.md``): every policy, every axis, one leaderboard.

    python -m baselines.benchmark --policies reference pd_ff computed_torque zero dpd_100hz \\
        dpd_tuned models/ppo_torque models/ppo_velocity --out results/benchmark
    python -m baselines.benchmark --preset quick --policies reference dpd_100hz --out /tmp/b

Policies are analytic names (:data:`baselines.reference.ANALYTIC`, ``dpd_tuned:PATH``) or
trained models (a ``model.zip``, a run directory, an RLlib checkpoint, a TorchRL run); a
directory whose ``seed_*/`` sub-directories each hold a model is one method with one run
per training seed. Every policy is scored on the *test* split (:func:`baselines.protocol.seeds`);
the validation split only picks each table's strongest analytic baseline.

**Tables.** The policies fall into groups by scenario, action level and the env options
their models were trained with (a group's analytic-only default: :data:`ANALYTIC_GROUPS`);
analytic policies join every group of their action level. Each group is scored on every
axis of :func:`axes`: the nominal condition at the group's swarm size, randomised dynamics
and sensor noise (:data:`baselines.compare.RANDOMIZED`), and, in the lattice scenarios, the
other swarm sizes of the preset (the start disc keeps its density). A table's env options
are its physics, scenario and horizon; each policy runs at its own rate (a learned model at
its training ``policy_period`` and with its ``residual`` flag, ``dpd_100hz`` and
``dpd_tuned`` every control period; ``reference`` at the table's: 10 Hz at the velocity
level, the learned policies' rate) on the same seeds, starts, noise keys and physics.

**The strongest analytic baseline** of a table is fixed by a rule, before any test seed is
run (:func:`pick_baseline`): of the table's analytic policies but the do-nothing floor,
the one with the best mean primary outcome (:data:`PRIMARY`) on the validation seeds of
the preset; ties go to the one listed first.

**Cells** (:func:`outcome_cells`): fractions per seed and counts as bootstrap means (BCa;
the interval stays inside the values' range), "settled" and "arrived" as Wilson
intervals, settle and arrival times as censored medians ("never" counted later than any
time) and restricted means (``min(t, T)``); a method with several runs has the IQM over
its runs × seeds with a stratified bootstrap over runs (:func:`baselines.stats.iqm_over_runs`)
and pooled counts for Wilson. **Paired differences** against the baseline: the mean over
seeds of ``method − baseline`` per seed (a method's per-seed value is the mean over its
runs), with its BCa interval (:func:`baselines.stats.paired`); marked where the interval
excludes zero.

Writes ``leaderboard.md`` and ``leaderboard.json`` (strict JSON) into ``--out``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env import strict_json
from swarm_env.config import SCENARIO_EPISODE, SCENARIOS, make_task

from . import protocol, stats
from ._cli import DefaultsHelp, UsageError, positive_float, positive_int, report_errors
from .compare import RANDOMIZED
from .evaluation import evaluate
from .reference import analytic_policy, is_analytic

__all__ = ["PRESETS", "Preset", "PRIMARY", "ANALYTIC_GROUPS", "OUTCOMES", "Method", "axes", "pick_baseline",
           "outcome_cells", "run_benchmark", "main"]


@dataclass(frozen=True)
class Preset:
    """A protocol's size: seeds, horizons, axes.

    Attributes:
        test_seeds: test seeds per table (``protocol.seeds("test", k)``).
        validation_seeds: validation seeds per analytic candidate (the baseline rule).
        episode_seconds: the horizon per scenario [s] (``None``: the scenario's default).
        n_robots: the swarm size of the nominal and randomised tables per scenario
            (``None``: the size the models were trained at, else the scenario's).
        sizes: the other swarm sizes of the size axis (lattice scenarios only).
        scenarios: the scenarios of the analytic-only groups.
        levels: the action levels of the analytic-only groups.
    """

    test_seeds: int
    validation_seeds: int
    episode_seconds: dict[str, float | None]
    n_robots: dict[str, int | None]
    sizes: tuple[int, ...]
    scenarios: tuple[str, ...] = ("formation", "leader", "obstacles")
    levels: tuple[str, ...] = ("torque", "velocity")


_NONE = {s: None for s in SCENARIOS}
PRESETS = {
    # the protocol: 16 test seeds, the scenarios' horizons (30 s; 60 s with a leader or obstacles)
    "full": Preset(16, 8, dict(_NONE), dict(_NONE), (10, 21, 40, 80)),
    # a smaller run that shows every axis (docs/results/benchmark_analytic)
    "small": Preset(6, 3, {"formation": 20.0, "aggregation": 20.0, "leader": 30.0, "obstacles": 30.0},
                    dict(_NONE), (10, 40)),
    # CI and tests: seconds, not minutes
    "quick": Preset(2, 1, {s: 1.0 for s in SCENARIOS}, {"formation": 6, "aggregation": 6, "leader": 4,
                                                         "obstacles": 4}, (4,)),
}

#: the primary outcome of each scenario and which way is better: the strongest-baseline rule
PRIMARY = {"formation": ("edge_fraction_within_10pct", 1), "aggregation": ("radius_of_gyration", -1),
           "leader": ("leader_distance_mean", -1), "obstacles": ("goal_reached_fraction", 1)}
#: the policy period of the velocity-level tables [s]: the learned stage-1 policies' 10 Hz, at which
#: ``reference`` acts there (each other policy brings its own rate)
VELOCITY_TABLE_PERIOD = 0.1
#: the base env options of the analytic policies' own groups, by (scenario, action level); the
#: velocity level acts at 10 Hz (the learned stage-1 policies' rate), so ``reference`` there is
#: the DPD at 10 Hz and ``dpd_100hz`` the DPD at its own rate
ANALYTIC_GROUPS = {("formation", "torque"): {"action_level": "torque"},
                   ("formation", "velocity"): {"action_level": "velocity",
                                               "policy_period": VELOCITY_TABLE_PERIOD},
                   ("aggregation", "torque"): {"scenario": "aggregation", "action_level": "torque"},
                   ("leader", "velocity"): {"scenario": "leader", "action_level": "velocity",
                                            "policy_period": VELOCITY_TABLE_PERIOD},
                   ("obstacles", "velocity"): {"scenario": "obstacles", "action_level": "velocity",
                                               "policy_period": VELOCITY_TABLE_PERIOD}}
#: the env options a table's axes set (stripped from a model's options to find its group)
AXIS_KEYS = ("randomize", "range_noise", "bearing_noise", "dropout", "n_robots", "init_radius",
             "episode_seconds", "max_cycles")
#: the env options each policy brings of its own (its rate, its action's meaning, its reward, and
#: the gains of the DPD inside the env: a residual's base, or the DPD over a torque-level policy)
OWN_KEYS = ("policy_period", "residual", "reward", "dpd")
#: the floor: never a baseline
FLOOR = "zero"

# outcome rows: (key, label, statistic, better); statistic: "mean" (bootstrap of per-seed
# values), "wilson:<metric>" (the fraction of seeds where <metric> is defined), "median:<metric>"
# (censored median), "rmean:<metric>" (restricted mean)
_COMMON = [("collisions", "collisions (contact onsets)", "mean", -1),
           ("contact_time", "time in contact [pair·s]", "mean", -1),
           ("slip_fraction", "wheel-time slipping", "mean", -1),
           ("effort", "effort ∫\\|u\\|²dt [N²m²s]", "mean", -1)]
_LATTICE = [("edge_fraction_within_10pct", "edges within 10 % of δ", "mean", 1),
            ("settled", "settled (fraction of seeds)", "wilson:convergence_time", 1),
            ("settle_median", "time to settle, median [s]", "median:convergence_time", -1),
            ("settle_rmean", "time to settle, restricted mean [s]", "rmean:convergence_time", -1),
            ("edge_error_mean", "edge error \\|l−δ\\|/δ", "mean", -1)]
OUTCOMES = {
    "formation": _LATTICE + _COMMON,
    "aggregation": [("radius_of_gyration", "radius of gyration [m]", "mean", -1)] + _LATTICE + _COMMON,
    "leader": [("leader_distance_mean", "followers' centroid to the leader, time mean [m]", "mean", -1),
               ("robots_lost", "followers lost at the end", "mean", -1)] + _LATTICE[:2] + _COMMON,
    "obstacles": [("goal_reached_fraction", "robots in the goal at the end", "mean", 1),
                  ("arrived", "arrived: 90 % in the goal (fraction of seeds)", "wilson:arrival_time", 1),
                  ("arrival_median", "arrival time, median [s]", "median:arrival_time", -1),
                  ("arrival_rmean", "arrival time, restricted mean [s]", "rmean:arrival_time", -1),
                  ("obstacle_contacts", "obstacle contacts (onsets)", "mean", -1),
                  ("edge_fraction_within_10pct", "edges within 10 % of δ", "mean", 1)] + _COMMON,
}


# ----------------------------------------------------------------------------- policies
@dataclass
class Method:
    """One row of the leaderboard: an analytic policy, or a trained method with one run per
    training seed (``runs``: paths of its models)."""

    spec: str
    name: str
    level: str | None  # None: analytic, joins every group it acts in
    runs: list[str] = dataclasses.field(default_factory=list)
    meta: dict[str, Any] = dataclasses.field(default_factory=dict)
    which: list[str] = dataclasses.field(default_factory=list)  # per run: "best" or "last"

    @property
    def analytic(self) -> bool:
        return not self.runs

    @property
    def trained_seconds(self) -> float | None:
        """The training episode's length [s] (from the model's env options)."""
        if self.analytic:
            return None
        opts = self.meta.get("env_options") or {}
        if "episode_seconds" in opts:
            return float(opts["episode_seconds"])
        return float(SCENARIO_EPISODE[opts.get("scenario", "formation")])

    def group_key(self) -> str:
        opts = {k: v for k, v in (self.meta.get("env_options") or {}).items()
                if k not in AXIS_KEYS + OWN_KEYS}
        opts.setdefault("scenario", "formation")
        return strict_json.dumps(dict(sorted(opts.items())))


def _run_dirs(path: Path) -> list[Path]:
    """The runs of a multi-seed run directory (``train.py --seeds``: its ``seeds.json``'s
    order, else its ``seed_<s>/`` sub-directories by seed); none for anything else."""
    if not path.is_dir():
        return []
    from .multiseed import seed_dirs

    return [d for _, d in seed_dirs(path)]


def _which(run: Path, model: str) -> str:
    """``"best"`` where ``model`` asks for it and the run kept a best-on-validation model
    (``best_model.zip``), else ``"last"``."""
    return "best" if model == "best" and Path(run).is_dir() and (Path(run) / "best_model.zip").is_file() \
        else "last"


def load_methods(specs: list[str], model: str = "best") -> list[Method]:
    """A :class:`Method` per spec; models are read for their metadata (nothing unpickled).
    ``model``: ``"best"`` takes each run's best-on-validation model where it has one (the
    validation split picks it, ``docs/benchmark.md``), ``"last"`` the last one."""
    from .policies import load_policy

    methods = []
    for spec in specs:
        if is_analytic(spec):
            methods.append(Method(spec, spec, None))
            continue
        path = Path(spec)
        runs = _run_dirs(path) or [path]
        metas, which = [], []
        for run in runs:
            which.append(_which(run, model))
            try:
                metas.append(load_policy(run, which=which[-1]).meta)
            except FileNotFoundError as exc:
                names = ", ".join(_analytic_names())
                raise FileNotFoundError(f"{exc} (analytic policies: {names})") from None
        levels = {m.get("action_level") for m in metas}
        if len(levels) != 1:
            raise ValueError(f"{spec}: its runs have different action levels {sorted(map(str, levels))}")
        name = path.name if path.name not in ("model.zip", "") else path.parent.name
        methods.append(Method(spec, name, metas[0]["action_level"], [str(r) for r in runs], metas[0], which))
    names = [m.name for m in methods]
    for i, m in enumerate(methods):
        if names.count(m.name) > 1:
            m.name = f"{m.name} ({i + 1})"
    return methods


def _analytic_names() -> tuple[str, ...]:
    from .reference import ANALYTIC

    return ANALYTIC


def acts_at(method: Method, level: str) -> bool:
    """``method`` is a policy of action level ``level``'s tables (analytic ones:
    :data:`baselines.reference.LEVELS`)."""
    if not method.analytic:
        return method.level == level
    from .reference import LEVELS

    base = method.spec.split(":", 1)[0].split("@", 1)[0]  # dpd_tuned:PATH, KIND@FILE
    return level in LEVELS.get(base, ("torque",))


class _OwnTask:
    """A trained policy with its own rate, residual flag and reward on a table's worlds."""

    own_task = True

    def __init__(self, policy: Any, task):
        self.policy, self.task = policy, task

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return self.policy.predict(observation, deterministic=True)


def _policies(method: Method, task, options: dict[str, Any]) -> list[Any]:
    """The policies (one per run) of ``method`` for the table of ``task`` / ``options``."""
    if method.analytic:
        return [analytic_policy(method.spec, task)]
    from .policies import load_policy

    out = []
    for run, which in zip(method.runs, method.which, strict=True):
        meta = load_policy(run, which=which).meta
        own = {k: v for k, v in (meta.get("env_options") or {}).items() if k in OWN_KEYS}
        base = {k: v for k, v in options.items() if k not in OWN_KEYS}
        own_task = make_task(**base, **own)
        out.append(_OwnTask(load_policy(run, own_task, which=which), own_task))
    return out


# ----------------------------------------------------------------------------- tables
def _scaled_radius(options: dict[str, Any], n: int) -> float:
    """The start disc's radius for ``n`` robots at the density of ``options``' default swarm."""
    opts = {k: v for k, v in options.items() if k not in ("n_robots", "init_radius")}
    base = make_task(**opts).config.swarm
    return base.init_radius * math.sqrt(n / base.n_robots)


def axes(group: dict[str, Any], preset: Preset) -> list[tuple[str, dict[str, Any]]]:
    """The tables of one group: ``(axis, env options)`` for the nominal condition, the
    randomised one, and each other swarm size of the preset (lattice scenarios)."""
    scenario = group.get("scenario", "formation")
    base = dict(group)
    seconds = preset.episode_seconds.get(scenario)
    base["episode_seconds"] = float(SCENARIO_EPISODE[scenario] if seconds is None else seconds)
    n0 = preset.n_robots.get(scenario)
    default_n = make_task(**base).config.n
    if n0 is not None and n0 != default_n:
        base["n_robots"] = n0
        base["init_radius"] = _scaled_radius(base, n0)
    n0 = make_task(**base).config.n
    out = [("nominal", base), ("randomized", {**base, **RANDOMIZED})]
    if scenario in ("formation", "aggregation"):
        for n in preset.sizes:
            if n != n0:
                out.append((f"N={n}", {**base, "n_robots": n, "init_radius": _scaled_radius(base, n)}))
    return out


def pick_baseline(validation: dict[str, float], better: int) -> str | None:
    """The strongest analytic baseline: the best mean primary outcome on the validation
    seeds (``validation``: name -> value, in the listed order; ties to the first listed)."""
    best, best_v = None, -math.inf
    for name, v in validation.items():
        score = better * v if math.isfinite(v) else -math.inf
        if best is None or score > best_v:
            best, best_v = name, score
    return best


def _matrix(values: list[list[float]]) -> np.ndarray:
    return np.asarray(values, dtype=np.float64)  # (runs, seeds)


def outcome_cells(metrics: list[dict[str, list[float]]], rows, horizon: float) -> dict[str, dict[str, Any]]:
    """The cells of one policy: per outcome row, the estimate and the per-seed values.

    ``metrics``: one metrics dict per run (metric -> per-seed values). Returns
    ``{key: {"statistic", "estimate" (Estimate.as_dict), "values" (runs, seeds)}}``; the
    per-seed values are what the paired differences use (for times, ``min(t, T)``; for
    "settled", 0 or 1)."""
    out = {}
    runs = len(metrics)
    for key, _label, statistic, _ in rows:
        kind, _, source = statistic.partition(":")
        raw = _matrix([m.get(source or key, [math.nan]) for m in metrics])
        if kind == "mean":
            vals = raw
            if runs == 1:
                est = stats.bootstrap(vals[0], "mean")
                label = "mean"
            else:
                keep = np.all(np.isfinite(vals), axis=0)
                est = stats.iqm_over_runs(vals[:, keep]) if keep.any() else stats.Estimate(
                    math.nan, math.nan, math.nan, 0)
                label = f"IQM over {runs} runs"
        else:
            event = np.isfinite(raw)
            if kind == "wilson":
                vals = event.astype(np.float64)
                est = stats.wilson(int(event.sum()), int(event.size))
                label = "Wilson"
            elif kind == "median":
                vals = np.minimum(np.where(event, raw, math.inf), horizon)
                est = stats.censored_median(raw.ravel())
                label = "censored median"
            else:  # rmean
                vals = np.minimum(np.where(event, raw, math.inf), horizon)
                est = stats.restricted_mean(raw.ravel(), horizon)
                label = f"restricted mean (T = {horizon:g} s)"
        out[key] = {"statistic": label, "estimate": est.as_dict(), "values": vals.tolist()}
    return out


def paired_cells(cells: dict[str, dict[str, Any]], base: dict[str, dict[str, Any]]) -> dict[str, dict]:
    """Paired per-seed differences ``method − baseline`` of every outcome: a method's per-seed
    value is the mean over its runs (:func:`baselines.stats.paired`); times as ``min(t, T)``
    (the restricted mean's row; ``None`` in the median's), "settled" as 0 or 1."""
    out = {}
    for key, cell in cells.items():
        a = np.nanmean(np.asarray(cell["values"], dtype=np.float64), axis=0) if cell["values"] else []
        if cell["statistic"] == "censored median":  # a median's paired difference: the restricted mean's row
            out[key] = None
            continue
        b = np.asarray(base[key]["values"], dtype=np.float64)[0]
        est = stats.paired(a, b)
        out[key] = est.as_dict() | {"excludes_zero": bool(est.n > 0 and est.excludes_zero())}
    return out


@dataclass
class _Log:
    total: float  # robot-seconds to simulate
    t0: float = dataclasses.field(default_factory=time.time)
    done: int = 0
    quiet: bool = False

    def __call__(self, what: str, weight: float) -> None:
        self.done += weight
        if self.quiet:
            return
        el = time.time() - self.t0
        eta = el / self.done * (self.total - self.done) if self.done else math.nan
        pct = 100 * self.done / self.total
        sys.stderr.write(f"[benchmark] {self.done:.0f}/{self.total:.0f} robot-seconds ({pct:4.0f} %), "
                         f"{el:6.0f} s, ETA {eta:5.0f} s: {what}\n")
        sys.stderr.flush()


def _groups(methods: list[Method], preset: Preset, scenarios: tuple[str, ...]) -> dict[str, dict[str, Any]]:
    """Group key -> base env options: the learned methods' groups, then the analytic ones."""
    groups: dict[str, dict[str, Any]] = {}
    for m in methods:
        if not m.analytic:
            opts = {k: v for k, v in (m.meta.get("env_options") or {}).items()
                    if k not in AXIS_KEYS + OWN_KEYS}
            if m.level == "velocity":  # the table's rate: the analytic `reference` acts at it
                opts["policy_period"] = VELOCITY_TABLE_PERIOD
            groups.setdefault(m.group_key(), opts)
    if any(m.analytic for m in methods):
        for (scenario, level), opts in ANALYTIC_GROUPS.items():
            if scenario not in scenarios or level not in preset.levels:
                continue
            key = strict_json.dumps(dict(sorted({"scenario": scenario, **{k: v for k, v in opts.items()
                                                                          if k not in OWN_KEYS}}.items())))
            if key not in groups and any(m.analytic and acts_at(m, level) for m in methods):
                groups[key] = dict(opts)
    return groups


def run_benchmark(specs: list[str], preset: Preset, scenarios: tuple[str, ...] | None = None,
                  quiet: bool = False, model: str = "best", split: str = "test") -> dict[str, Any]:
    """Run the protocol: every table of every group; returns the leaderboard's JSON object.
    ``model``: which model of each trained run (:func:`load_methods`). ``split="validation"``
    puts the tables on validation seeds instead of test seeds (from :data:`VALIDATION_TABLE_OFFSET`
    into the split, past the seeds of the baseline rule and of evaluation while training): a
    leaderboard to choose a method's configuration on, never a result."""
    if split not in ("test", "validation"):
        raise ValueError(f"split must be 'test' or 'validation', got {split!r}")
    methods = load_methods(specs, model)
    scenarios = preset.scenarios if scenarios is None else scenarios
    groups = _groups(methods, preset, scenarios)
    test = protocol.seeds(split, preset.test_seeds, 0 if split == "test" else VALIDATION_TABLE_OFFSET)
    valid = protocol.seeds("validation", preset.validation_seeds)
    plan = []
    for group in groups.values():
        level = group.get("action_level", "torque")
        members = [m for m in methods if acts_at(m, level) and (m.analytic or Method.group_key(m) ==
                                                                 _key_of(group))]
        if not members:
            continue
        for axis, options in axes(group, preset):
            plan.append((axis, options, members))
    total = 0
    for _, options, members in plan:
        task = make_task(**options)
        n = task.config.n * task.episode_seconds
        for m in members:
            candidate = m.analytic and m.spec != FLOOR
            total += n * (len(test) * max(1, len(m.runs)) + (len(valid) if candidate else 0))
    log = _Log(max(total, 1), quiet=quiet)
    tables = []
    for axis, options, members in plan:
        tables.append(_table(axis, options, members, test, valid, log))
    return {"protocol": "docs/benchmark.md", "preset": dataclasses.asdict(preset), "split": split,
            "test_seeds": test,
            "validation_seeds": valid, "baseline_rule": BASELINE_RULE, "policies": specs,
            "methods": {m.name: {"spec": m.spec, "runs": m.runs, "models": m.which, "action_level": m.level,
                                 "trained_episode_seconds": m.trained_seconds} for m in methods},
            "tables": tables}


#: where a validation-split leaderboard's table seeds start in the validation split: past the
#: seeds the baseline rule and the evaluation while training use (the first few of the split)
VALIDATION_TABLE_OFFSET = 1000

BASELINE_RULE = ("the strongest analytic baseline of a table: of its analytic policies except the do-nothing "
                 "floor, the best mean primary outcome on the validation seeds (ties: the one listed first); "
                 "fixed before any test seed runs")


def _key_of(group: dict[str, Any]) -> str:
    opts = dict(group)
    opts.setdefault("scenario", "formation")
    return strict_json.dumps(dict(sorted({k: v for k, v in opts.items() if k not in OWN_KEYS}.items())))


def _label(method: Method, pol: Any, task) -> str:
    if not method.analytic:
        return method.name
    if method.spec == "reference":
        stage = "PD" if task.action_level == "torque" else f"DPD, {1 / task.policy_period:g} Hz"
        return f"reference (paper's {stage})"
    if method.spec.startswith("dpd_"):
        return f"{method.name} ({1 / pol.task.policy_period:g} Hz)" if task.action_level == "velocity" \
            else f"{method.name} (tuned DPD + PD)"
    return method.name


def _table(axis: str, options: dict[str, Any], members: list[Method], test: list[int], valid: list[int],
           log: _Log) -> dict[str, Any]:
    task = make_task(**options)
    scenario = options.get("scenario", "formation")
    primary, better = PRIMARY[scenario]
    rows = OUTCOMES[scenario]
    horizon = task.episode_seconds
    n = task.config.n
    work = n * horizon  # robot-seconds per seed, for the progress lines
    where = f"{scenario}/{task.action_level}/{axis} (N = {n}, {horizon:g} s)"
    # the baseline rule: the analytic candidates on the validation seeds, before any test seed
    candidates: dict[str, float] = {}
    for m in members:
        if m.analytic and m.spec != FLOOR:
            pol = _policies(m, task, options)[0]
            res = evaluate(pol, task, valid)
            candidates[m.name] = float(np.nanmean(res.metrics[primary])) if np.isfinite(
                res.metrics[primary]).any() else math.nan
            log(f"{where}: {m.name} on {len(valid)} validation seeds", work * len(valid))
    baseline = pick_baseline(candidates, better)
    policies: dict[str, Any] = {}
    for m in members:
        pols = _policies(m, task, options)
        per_run = []
        for r, pol in enumerate(pols):
            per_run.append(evaluate(pol, task, test).metrics)
            log(f"{where}: {m.name}" + (f" run {r + 1}/{len(pols)}" if len(pols) > 1 else "")
                + f" on {len(test)} {protocol.split_of(test[0])} seeds", work * len(test))
        trained = m.trained_seconds
        policies[m.name] = {
            "label": _label(m, pols[0], task), "spec": m.spec, "analytic": m.analytic, "runs": len(pols),
            "models": m.which,
            "rate_hz": 1.0 / getattr(pols[0], "task", task).policy_period,
            "trained_episode_seconds": trained,
            "longer_horizon_than_trained": bool(trained is not None and horizon > trained + 1e-9),
            "outcomes": outcome_cells(per_run, rows, horizon),
        }
    if baseline is not None:
        base = policies[baseline]["outcomes"]
        for name, p in policies.items():
            if name != baseline:
                p["paired"] = paired_cells(p["outcomes"], base)
    return {"id": f"{scenario}/{task.action_level}/{axis}", "scenario": scenario,
            "action_level": task.action_level, "axis": axis, "n_robots": n, "episode_seconds": horizon,
            "env_options": options,
            "primary": primary, "baseline": baseline, "validation": candidates, "policies": policies}


# ----------------------------------------------------------------------------- markdown
def fmt_cell(est: dict[str, Any], digits: int = 3) -> str:
    return stats.Estimate(*(float(est[k]) if est[k] is not None else math.nan for k in ("value", "lo", "hi")),
                          int(est["n"])).fmt(digits)


def markdown(board: dict[str, Any], command: str = "") -> str:
    """The leaderboard as markdown: a summary, then one section per table."""
    p = board["preset"]
    test = board["test_seeds"]
    split = board.get("split", "test")
    title = "# Leaderboard" if split == "test" else \
        "# Validation leaderboard (validation seeds: for choosing a configuration, not a result)"
    lines = [title, "",
             f"The protocol of `docs/benchmark.md`: {p['test_seeds']} {split} seeds per table "
             f"({test[0]}–{test[-1]}, the {split} split), the strongest analytic baseline per table "
             f"picked on "
             f"{p['validation_seeds']} validation seeds ({board['validation_seeds'][0]}–"
             f"{board['validation_seeds'][-1]}) by the rule: {board['baseline_rule']}.",
             "Cells: value [95 % interval]. Per-seed means and counts: BCa bootstrap of the mean; settled "
             "/ arrived: Wilson; times: censored median (`never` past the horizon) and restricted mean; a "
             "method with several training runs: IQM over runs × seeds, stratified bootstrap over runs. "
             "Δ: paired per-seed difference against the table's baseline (BCa), **bold** where its "
             "interval excludes 0. † a model judged on a longer horizon than it trained on.", ""]
    if command:
        lines += [f"Command: `{command}`", ""]
    lines += ["## Summary: the primary outcome", "",
              "| table | horizon | baseline | primary outcome: each policy (Δ vs baseline) |",
              "|---|---|---|---|"]
    for t in board["tables"]:
        cells = []
        for name, pol in t["policies"].items():
            c = fmt_cell(pol["outcomes"][t["primary"]]["estimate"])
            d = pol.get("paired", {}).get(t["primary"])
            if d is not None:
                ds = f"Δ {fmt_cell(d)}"
                c += f" ({'**' + ds + '**' if d['excludes_zero'] else ds})"
            cells.append(f"{name}{'†' if pol['longer_horizon_than_trained'] else ''}: {c}")
        lines.append(f"| `{t['id']}` N={t['n_robots']} | {t['episode_seconds']:g} s | {t['baseline']} | "
                     + "<br>".join(cells) + " |")
    for t in board["tables"]:
        names = list(t["policies"])
        rows = OUTCOMES[t["scenario"]]
        lines += ["", f"## `{t['id']}`: {t['n_robots']} robots, {t['episode_seconds']:g} s", "",
                  f"Env options: `{strict_json.dumps(t['env_options'])}`. Primary outcome `{t['primary']}`; "
                  f"the strongest analytic baseline: **{t['baseline']}** (validation means: "
                  + ", ".join(f"{k} {v:.3g}" if v is not None and math.isfinite(v) else f"{k} –"
                              for k, v in t["validation"].items()) + ").", ""]
        heads = []
        for n in names:
            pol = t["policies"][n]
            extra = []
            if pol["runs"] > 1:
                extra.append(f"{pol['runs']} runs")
            if "best" in pol.get("models", []):
                extra.append("best on validation" if set(pol["models"]) == {"best"}
                             else f"models {'/'.join(pol['models'])}")
            if pol["longer_horizon_than_trained"]:
                extra.append(f"† trained on {pol['trained_episode_seconds']:g} s")
            heads.append(pol["label"] + (f" ({', '.join(extra)})" if extra else ""))
        lines += ["| outcome | " + " | ".join(heads) + " |", "|---|" + "---|" * len(names)]
        for key, label, _, _ in rows:
            lines.append(f"| {label} | " + " | ".join(fmt_cell(t["policies"][n]["outcomes"][key]["estimate"])
                                                     for n in names) + " |")
        others = [n for n in names if n != t["baseline"] and "paired" in t["policies"][n]]
        if others:
            lines += ["", f"Paired differences against {t['baseline']} (method − baseline, per seed):", "",
                      "| outcome | " + " | ".join(others) + " |", "|---|" + "---|" * len(others)]
            for key, label, _, _ in rows:
                cells = []
                for n in others:
                    d = t["policies"][n]["paired"][key]
                    if d is None:
                        cells.append("(see the restricted mean)")
                        continue
                    s = fmt_cell(d)
                    cells.append(f"**{s}**" if d["excludes_zero"] else s)
                lines.append(f"| Δ {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- CLI
def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m baselines.benchmark", allow_abbrev=False,
                                 formatter_class=DefaultsHelp,
                                 description="Run the benchmark protocol (docs/benchmark.md) for a set of "
                                             "policies on the test split and write one leaderboard.")
    ap.add_argument("--policies", nargs="+", required=True,
                    help="analytic policies (reference, pd_ff, computed_torque, sliding_mode, KIND@FILE: a "
                         "tracker with tuned gains, zero, dpd_100hz: the DPD at its own rate, dpd_tuned: "
                         "the tuned gains of docs/results/tune_formation/best_gains.json, dpd_tuned:PATH: "
                         "of the file PATH) and trained models (model.zip, a run directory, a directory of "
                         "seed_*/ runs: one method, a run per training seed)")
    ap.add_argument("--out", type=Path, required=True,
                    help="output directory (leaderboard.md, leaderboard.json)")
    ap.add_argument("--preset", default="full", choices=list(PRESETS),
                    help="full: the protocol (16 test seeds, the scenarios' horizons, N = 10/21/40/80); "
                         "small: 6 test seeds, 20 s (30 s with a leader or obstacles), N = 10/40; quick: 2 "
                         "seeds, 1 s, tiny swarms (CI)")
    ap.add_argument("--test-seeds", type=positive_int, default=None,
                    help="seeds per table, of the --split (default: the preset's)")
    ap.add_argument("--validation-seeds", type=positive_int, default=None,
                    help="validation seeds of the baseline rule (default: the preset's)")
    ap.add_argument("--episode-seconds", type=positive_float, default=None,
                    help="one horizon for every scenario [s] (default: the preset's)")
    ap.add_argument("--sizes", type=positive_int, nargs="+", default=None,
                    help="swarm sizes of the size axis (default: the preset's)")
    ap.add_argument("--scenarios", nargs="+", default=None, choices=list(SCENARIOS),
                    help="scenarios of the analytic policies' own tables (default: the preset's)")
    ap.add_argument("--split", default="test", choices=["test", "validation"],
                    help="the tables' seeds: test (the leaderboard) or validation (a leaderboard for "
                         "choosing a method's configuration on, seeds past the baseline rule's)")
    ap.add_argument("--levels", nargs="+", default=None, choices=["torque", "velocity"],
                    help="action levels of the analytic policies' own tables (default: both)")
    ap.add_argument("--model", default="best", choices=["best", "last"],
                    help="which model of a trained run: best (its best_model.zip, picked on the validation "
                         "seeds while training, where it has one; else its last) or last")
    ap.add_argument("--torch-threads", type=positive_int, default=1, help="torch threads for inference")
    ap.add_argument("--quiet", action="store_true", help="no progress lines")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return report_errors("baselines.benchmark", lambda: _main(args, argv), (ValueError, ImportError,
                                                                            FileNotFoundError))


def _main(args: argparse.Namespace, argv: list[str] | None) -> int:
    try:
        import torch

        torch.set_num_threads(args.torch_threads)
    except ImportError:
        pass
    preset = PRESETS[args.preset]
    changes: dict[str, Any] = {}
    if args.test_seeds is not None:
        changes["test_seeds"] = args.test_seeds
    if args.validation_seeds is not None:
        changes["validation_seeds"] = args.validation_seeds
    if args.episode_seconds is not None:
        changes["episode_seconds"] = {s: args.episode_seconds for s in SCENARIOS}
    if args.sizes is not None:
        changes["sizes"] = tuple(args.sizes)
    if args.scenarios is not None:
        changes["scenarios"] = tuple(args.scenarios)
    if args.levels is not None:
        changes["levels"] = tuple(args.levels)
    preset = dataclasses.replace(preset, **changes)
    load_methods(args.policies, args.model)  # a bad spec is refused before OUT exists
    if args.out.exists() and not args.out.is_dir():
        raise UsageError(f"--out {args.out}: exists and is not a directory")
    t0 = time.time()
    board = run_benchmark(args.policies, preset, quiet=args.quiet, model=args.model, split=args.split)
    board["wall_seconds"] = time.time() - t0
    command = "python -m baselines.benchmark " + " ".join(argv if argv is not None else sys.argv[1:])
    board["command"] = command
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "leaderboard.json").write_text(strict_json.dumps(board, indent=1))
    text = markdown(board, command)
    (args.out / "leaderboard.md").write_text(text)
    print(text)
    print(f"wrote {args.out / 'leaderboard.md'}, {args.out / 'leaderboard.json'} "
          f"({board['wall_seconds']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
