"""Strict JSON: every JSON file the project writes is standard JSON (``null``, never ``NaN``).

Python's ``json.dumps`` writes ``NaN``, ``Infinity`` and ``-Infinity`` by default, which
strict parsers (``jq``, JavaScript's ``JSON.parse``, Rust's ``serde_json``) refuse. Every
writer in ``swarm_env``, ``baselines`` and ``benchmarks`` goes through :func:`dumps`, which
replaces each non-finite float by ``null`` (:func:`json_ready`) and then encodes with
``allow_nan=False``, so that a value that slipped through raises instead of being written.
:func:`loads` is the matching strict parser (it refuses ``NaN`` and the infinities).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import PurePath
from typing import Any

import numpy as np

__all__ = ["json_ready", "dumps", "loads"]


def json_ready(value: Any) -> Any:
    """``value`` with every non-finite float replaced by ``None`` (JSON has no NaN), numpy
    scalars and arrays turned into Python numbers and lists, tuples into lists."""
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_ready(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def _fallback(value: Any) -> str:
    if isinstance(value, PurePath):
        return str(value)
    raise TypeError(f"{type(value).__name__} {value!r} is not JSON serialisable")


def dumps(value: Any, *, default: Callable[[Any], Any] | None = None, **kwargs: Any) -> str:
    """``json.dumps`` of :func:`json_ready` ``(value)`` with ``allow_nan=False``.

    ``default`` converts objects JSON does not know (its result is made JSON-ready too);
    without it, paths become strings and anything else is a ``TypeError``.
    """
    convert = default or _fallback
    return json.dumps(json_ready(value), allow_nan=False, default=lambda v: json_ready(convert(v)), **kwargs)


def _refuse_constant(name: str) -> Any:
    raise ValueError(f"not strict JSON: {name}")


def loads(text: str | bytes) -> Any:
    """``json.loads`` that refuses ``NaN``, ``Infinity`` and ``-Infinity`` (``ValueError``)."""
    return json.loads(text, parse_constant=_refuse_constant)
