"""The benchmark protocol's named seed splits (``docs/benchmark.md``).

Three disjoint ranges of environment seeds, each a block of 10,000 consecutive integers:

* ``"train"``: the seeds training runs reset their worlds with (``train.py --seed s``
  seeds world ``k`` of a run with ``s + k``; ``s`` below 10,000 keeps every world inside
  the block);
* ``"validation"``: model selection while training (the best-on-validation model), the
  tuning of analytic gains (``baselines.tune``), any choice a method makes;
* ``"test"``: the tables and leaderboards, never used to pick anything.

No document before this protocol used seeds of 20,000 or more, so the validation and test
blocks hold no seed that any earlier result was chosen on.
"""

from __future__ import annotations

__all__ = ["SPLITS", "SPLIT_SIZE", "seeds", "split_of"]

#: the first seed of each split
SPLITS = {"train": 0, "validation": 20_000, "test": 30_000}
#: seeds per split
SPLIT_SIZE = 10_000


def seeds(split: str, k: int, offset: int = 0) -> list[int]:
    """The ``k`` seeds of ``split`` starting ``offset`` seeds into it.

    Raises ``ValueError`` for an unknown split or a range that leaves the split."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {sorted(SPLITS)}, got {split!r}")
    if isinstance(k, bool) or not isinstance(k, int) or k < 1:
        raise ValueError(f"k must be a positive int, got {k!r}")
    if isinstance(offset, bool) or not isinstance(offset, int) or offset < 0 or offset + k > SPLIT_SIZE:
        raise ValueError(f"offset + k must lie in [0, {SPLIT_SIZE}], got offset={offset!r}, k={k}")
    first = SPLITS[split] + offset
    return list(range(first, first + k))


def split_of(seed: int) -> str | None:
    """The split that ``seed`` belongs to, or ``None`` outside every split."""
    for name, first in SPLITS.items():
        if first <= seed < first + SPLIT_SIZE:
            return name
    return None
