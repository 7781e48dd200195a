"""Seed splits: a fixed, disjoint partition with the stated fractions."""

import pytest

from scenarios import splits


def test_partition_is_fixed_disjoint_and_proportional():
    first = [splits.split_of(s) for s in range(20000)]
    assert first == [splits.split_of(s) for s in range(20000)]
    for name, frac in splits.FRACTIONS.items():
        assert abs(first.count(name) / 20000 - frac) < 0.01
    assert first[:12] == [splits.split_of(s) for s in range(12)]


def test_seeds_of_a_split_and_require():
    test = splits.seeds("test", 50)
    assert len(test) == 50 and all(splits.split_of(s) == "test" for s in test)
    assert not set(test) & set(splits.seeds("train", 400))
    splits.require("test", test)
    with pytest.raises(ValueError, match="seed .* belongs to the train split"):
        splits.require("test", [splits.seeds("train", 1)[0]])
    with pytest.raises(ValueError, match="split"):
        splits.seeds("holdout", 3)


def test_parse_seeds():
    assert splits.parse_seeds("0-4") == [0, 1, 2, 3, 4]
    assert splits.parse_seeds("7") == [7]
    assert splits.parse_seeds("1,4,10-12") == [1, 4, 10, 11, 12]
    for bad in ("-3", "5-2", "a-b", "", "1.5", "3--4", None):
        with pytest.raises(ValueError, match="seeds"):
            splits.parse_seeds(bad)
