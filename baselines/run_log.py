"""A run's ``progress.json``: the training rows and the evaluations while training.

Two layouts are read, one is written:

* **version 1** (every run before the validation while training, and the RLlib and
  TorchRL backends today): a JSON list of training rows, each with ``timesteps`` (robot-steps)
  and ``wall_s`` (seconds since the run started), then ``episode_return`` and the swarm
  metrics of the training episodes that ended;
* **version 2** (``train.py`` with the SB3 backend): a JSON object ::

      {"format": "swarm_env/progress", "version": 2,
       "training": [rows of version 1],
       "validation": null | {"seeds": [...], "episode_seconds": T, "metric": key,
                             "better": 1 | -1, "label": "...",
                             "reference": {"mean": {metric: v}, "values": {metric: [one per seed]}},
                             "rows": [{"timesteps": s, "wall_s": w, "eval_s": e,
                                       "mean": {...}, "values": {...}}],
                             "best": null | {"timesteps": s, "value": v}}}

  (:mod:`baselines.validation` writes the ``validation`` part: the policy evaluated
  deterministically on the protocol's validation seeds every ``--eval-every`` robot-steps).

:func:`read_progress` returns the training rows of either layout (so every reader of the
learning curve keeps working), :func:`read_validation` the validation part of version 2.
Files are strict JSON (``null`` for an undefined value) and written atomically.
"""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path
from typing import Any

from swarm_env import strict_json

__all__ = ["FORMAT", "VERSION", "RunLog", "read_progress", "read_validation", "progress_document"]

FORMAT = "swarm_env/progress"
VERSION = 2


def _finite_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _nan_for_null(value: Any) -> Any:
    if value is None:
        return math.nan
    if isinstance(value, dict):
        return {k: _nan_for_null(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_nan_for_null(v) for v in value]
    return value


def _load(path: Path) -> tuple[Any, str | None]:
    """The parsed file, or ``(None, why)``; ``FileNotFoundError`` passes through."""
    try:
        return json.loads(Path(path).read_text()), None
    except (json.JSONDecodeError, UnicodeDecodeError, OSError) as exc:
        if isinstance(exc, FileNotFoundError):
            raise
        return None, f"not read ({type(exc).__name__}: {exc})"


def _is_v2(data: Any) -> bool:
    return isinstance(data, dict) and data.get("format") == FORMAT and data.get("version") == VERSION


def _bad_row(rows: list[Any]) -> str | None:
    for i, row in enumerate(rows):
        bad = [k for k in ("timesteps", "wall_s") if not _finite_number(row.get(k) if isinstance(row, dict)
                                                                          else None)]
        if bad:
            shown = row.get(bad[0]) if isinstance(row, dict) else row
            return f"row {i}: {bad[0]} = {shown!r} is not a finite number"
    return None


def read_progress(path: Path, done: int) -> list[dict[str, Any]] | None:
    """The learning-curve rows of a ``progress.json`` (either layout) up to ``done``
    robot-steps (a resumed run's curve so far), or ``None`` when there is no such file.

    A file that is not a list of rows (or a version-2 object holding one) with a finite
    number ``timesteps`` and ``wall_s`` in each is passed over with a warning naming it and
    the first bad row (``[]``: the curve restarts); ``null`` values (strict JSON's NaN) are
    read as NaN.
    """
    path = Path(path)
    try:
        data, why = _load(path)
    except FileNotFoundError:
        return None
    if why is not None:
        warnings.warn(f"{path}: {why}; the learning curve restarts", stacklevel=2)
        return []
    rows = data.get("training") if _is_v2(data) else data
    problem = None if isinstance(rows, list) else f"a JSON {type(data).__name__}, not a list of rows"
    if problem is None:
        problem = _bad_row(rows)
    if problem is not None:
        warnings.warn(f"{path}: {problem}; the learning curve restarts", stacklevel=2)
        return []
    return [_nan_for_null(r) for r in rows if r["timesteps"] <= done]


def read_validation(path: Path, done: int | None = None) -> dict[str, Any] | None:
    """The ``validation`` part of a version-2 ``progress.json`` with its rows up to ``done``
    robot-steps (all of them for ``None``), ``null`` read as NaN; ``None`` where the file is
    missing, of version 1, or has no validation. A version-2 file whose validation rows lack
    a finite ``timesteps`` or ``wall_s`` is passed over with a warning naming it."""
    path = Path(path)
    try:
        data, why = _load(path)
    except FileNotFoundError:
        return None
    if why is not None or not _is_v2(data) or not isinstance(data.get("validation"), dict):
        return None
    val = dict(data["validation"])
    rows = val.get("rows")
    problem = "its validation rows are not a list" if not isinstance(rows, list) else _bad_row(rows)
    if problem is not None:
        warnings.warn(f"{path}: validation {problem}; passed over", stacklevel=2)
        return None
    val = _nan_for_null(val)
    val["rows"] = [r for r in val["rows"] if done is None or r["timesteps"] <= done]
    return val


def progress_document(training: list[dict[str, Any]], validation: dict[str, Any] | None) -> dict[str, Any]:
    """The version-2 object that :class:`RunLog` writes."""
    return {"format": FORMAT, "version": VERSION, "training": training, "validation": validation}


class RunLog:
    """The rows of one run, saved as a version-2 ``progress.json`` in ``out``.

    ``training`` is the list of training rows (the callbacks append to it),
    ``validation`` the validation part or ``None`` (no evaluation while training)."""

    def __init__(self, out: Path, training: list[dict[str, Any]] | None = None,
                 validation: dict[str, Any] | None = None):
        self.out = Path(out)
        self.training: list[dict[str, Any]] = list(training or [])
        self.validation = validation

    @property
    def path(self) -> Path:
        return self.out / "progress.json"

    def save(self) -> None:
        from .runs import atomic_write_text

        atomic_write_text(self.path, strict_json.dumps(progress_document(self.training, self.validation),
                                                       indent=1))
