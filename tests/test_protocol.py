"""The benchmark protocol's seed splits are disjoint and refuse ranges outside them."""

import pytest

from baselines.protocol import SPLIT_SIZE, SPLITS, seeds, split_of


def test_splits_are_disjoint_and_seeds_stay_in_their_split():
    blocks = {name: set(seeds(name, SPLIT_SIZE)) for name in SPLITS}
    names = list(blocks)
    for a in range(len(names)):
        for b in range(a + 1, len(names)):
            assert not blocks[names[a]] & blocks[names[b]]
    for name in SPLITS:
        assert {split_of(s) for s in seeds(name, 16, offset=100)} == {name}
    assert seeds("test", 3) == [SPLITS["test"], SPLITS["test"] + 1, SPLITS["test"] + 2]
    assert split_of(SPLITS["test"] + SPLIT_SIZE) is None


@pytest.mark.parametrize("args", [("holdout", 4), ("test", 0), ("test", 2, SPLIT_SIZE - 1), ("test", 2, -1)])
def test_bad_ranges_raise(args):
    with pytest.raises(ValueError):
        seeds(*args)
