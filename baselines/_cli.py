"""What the command lines share: argument types that refuse bad numbers, the help formatter,
one clear line instead of a traceback for the errors a user can fix, and a stop on request."""

from __future__ import annotations

import argparse
import math
import signal
import sys
from collections.abc import Callable
from typing import Any

__all__ = ["UsageError", "positive_int", "non_negative_int", "positive_float", "non_negative_float",
           "robot_count", "failure_rate", "report_errors", "StopRequest", "DefaultsHelp"]


class UsageError(Exception):
    """A mistake in the command line or in a file it names; reported as one line."""


def _number(text: str, cast: Callable[[str], float | int], what: str, ok: Callable[[float], bool]):
    try:
        value = cast(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not {what}") from None
    if not (math.isfinite(value) and ok(value)):
        raise argparse.ArgumentTypeError(f"{text!r} is not {what}")
    return value


def positive_int(text: str) -> int:
    """An integer ≥ 1 (``--n-worlds 0`` is refused, not replaced by a default)."""
    return _number(text, int, "an integer >= 1", lambda v: v >= 1)


def non_negative_int(text: str) -> int:
    """An integer ≥ 0."""
    return _number(text, int, "an integer >= 0", lambda v: v >= 0)


def _float_or_int(text: str) -> float:
    return float(text)


def positive_float(text: str) -> float:
    """A finite number > 0 (``nan``, ``inf``, ``0`` and negatives are refused)."""
    return _number(text, _float_or_int, "a finite number > 0", lambda v: v > 0)


def non_negative_float(text: str) -> float:
    """A finite number ≥ 0."""
    return _number(text, _float_or_int, "a finite number >= 0", lambda v: v >= 0)


def robot_count(text: str) -> int | tuple[int, int]:
    """``N`` (an integer >= 1) or ``LO:HI`` (a range drawn at each reset, 1 <= LO <= HI), as
    the environments' ``n_robots`` takes it (an ``int`` or a ``(lo, hi)`` pair)."""
    from swarm_env.params import MAX_ROBOTS

    what = f"N or LO:HI with 1 <= LO <= HI <= {MAX_ROBOTS:,}"
    parts = text.split(":")
    if len(parts) > 2:
        raise argparse.ArgumentTypeError(f"{text!r} is not {what}")
    try:
        values = [int(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not {what}") from None
    if not all(1 <= v <= MAX_ROBOTS for v in values) or values[0] > values[-1]:
        raise argparse.ArgumentTypeError(f"{text!r} is not {what}")
    return values[0] if len(values) == 1 else (values[0], values[1])


def failure_rate(text: str) -> float:
    """Robots stopped per minute per world: a finite number in [0, 1e4]
    (:class:`swarm_env.config.ScenarioParams`)."""
    return _number(text, _float_or_int, "a number of robots per minute in [0, 10000]",
                   lambda v: 0 <= v <= 1e4)


class DefaultsHelp(argparse.ArgumentDefaultsHelpFormatter):
    """Shows a flag's default unless it is None or the help already says it."""

    def _get_help_string(self, action):
        if action.default is None or action.required or "default" in (action.help or ""):
            return action.help
        return super()._get_help_string(action)


def report_errors(prog: str, fn: Callable[[], int], errors: tuple[type[BaseException], ...] = ()) -> int:
    """Run ``fn``; a :class:`UsageError`, ``FileNotFoundError`` or one of ``errors`` becomes
    ``prog: error: <message>`` on stderr and exit status 2."""
    try:
        return fn()
    except (UsageError, FileNotFoundError, *errors) as exc:
        sys.stderr.write(f"{prog}: error: {exc}\n")
        return 2


class StopRequest:
    """``with StopRequest("iteration") as stop:`` a training loop that checks ``stop.signum``
    between its units of work. SIGINT or SIGTERM (a scheduler's stop) asks it to stop after the
    current ``unit`` (an update is not interrupted half-way); a second one raises
    ``KeyboardInterrupt`` at once. The handlers in force before are restored on exit."""

    def __init__(self, unit: str = "iteration") -> None:
        self.unit = unit
        self.signum: int | None = None
        self._old: dict[int, Any] = {}

    def __enter__(self) -> StopRequest:
        for s in (signal.SIGINT, signal.SIGTERM):
            self._old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc: Any) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)

    def _handle(self, signum: int, frame: Any) -> None:
        if self.signum is not None:
            raise KeyboardInterrupt
        self.signum = signum
        sys.stderr.write(f"\n[train] {signal.Signals(signum).name}: saving a checkpoint after this "
                         f"{self.unit} (send it again to stop at once)\n")
