"""Several training seeds in one run directory: the layout, and which seeds are done.

``train.py --seeds 0 1 2 --out OUT`` trains one run per seed, one after the other::

    OUT/seeds.json                 the seeds, the command (its arguments), the backend
    OUT/seed_0/                    a complete run directory, as ``--seed 0 --out OUT/seed_0`` writes
    OUT/seed_1/ ...
    OUT/validation_curves.png      every seed's validation curve and the band across seeds
    OUT/validation_curves.json     (baselines.curves)

Backend-neutral: the backend says when a seed's directory holds a finished run
(:func:`seed_status` takes its ``finished`` test); ``train.py --resume OUT`` resumes the
seeds that started and did not finish, trains the ones that never started with the
recorded arguments, and skips the finished ones.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from swarm_env import strict_json

__all__ = ["SEEDS_FILE", "seed_dir", "is_multiseed", "write_plan", "read_plan", "seed_status", "seed_dirs"]

SEEDS_FILE = "seeds.json"


def seed_dir(out: Path, seed: int) -> Path:
    """The run directory of ``seed`` in the multi-seed run ``out``: ``out/seed_<seed>``."""
    return Path(out) / f"seed_{int(seed)}"


def is_multiseed(path: Path) -> bool:
    """Whether ``path`` is a directory written by ``train.py --seeds`` (it holds ``seeds.json``)."""
    return (Path(path) / SEEDS_FILE).is_file()


def write_plan(out: Path, seeds: list[int], argv: list[str], backend: str) -> None:
    from .runs import atomic_write_text

    plan = {"seeds": [int(s) for s in seeds], "argv": list(argv), "backend": backend,
            "runs": {str(s): seed_dir(out, s).name for s in seeds}}
    Path(out).mkdir(parents=True, exist_ok=True)
    atomic_write_text(Path(out) / SEEDS_FILE, strict_json.dumps(plan, indent=2))


def read_plan(out: Path) -> dict[str, Any]:
    """``seeds.json`` of a multi-seed run; a ``ValueError`` naming the file when it is not one."""
    path = Path(out) / SEEDS_FILE
    try:
        plan = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not read ({type(exc).__name__}: {exc})") from None
    ok = isinstance(plan, dict) and isinstance(plan.get("seeds"), list) and plan["seeds"] \
        and all(isinstance(s, int) and not isinstance(s, bool) for s in plan["seeds"]) \
        and isinstance(plan.get("argv"), list) and all(isinstance(a, str) for a in plan["argv"])
    if not ok:
        raise ValueError(f"{path}: not a multi-seed plan (a list of integer seeds and the arguments)")
    return plan


def seed_dirs(out: Path) -> list[tuple[int, Path]]:
    """``(seed, directory)`` of a multi-seed run, in its plan's order; of ``out``'s
    ``seed_<s>`` directories where it has no ``seeds.json``."""
    out = Path(out)
    if is_multiseed(out):
        return [(s, seed_dir(out, s)) for s in read_plan(out)["seeds"]]
    found = []
    for d in out.glob("seed_*"):
        tail = d.name[len("seed_"):]
        if d.is_dir() and tail.lstrip("-").isdigit():
            found.append((int(tail), d))
    return sorted(found)


def seed_status(directory: Path, finished: Callable[[Path], bool | None]) -> str:
    """``"finished"``, ``"started"`` (something to resume from) or ``"new"`` (nothing to
    resume: never started, or killed before its first checkpoint). ``finished(directory)``
    is the backend's test: ``True``, ``False`` (started, not finished) or ``None`` (nothing
    there to resume)."""
    state = finished(Path(directory)) if Path(directory).is_dir() else None
    return "new" if state is None else ("finished" if state else "started")
