"""Splits: no test object leaks into training, hold-out and ratio splits as documented."""

from __future__ import annotations

from pathlib import Path

import pytest

from vtlog.training.datasets import EpisodeRecord
from vtlog.training.splits import SplitError, make_splits, parse_split


def records(objects: int, per_object: int, classes: tuple[str, ...] = ("box",)) -> list[EpisodeRecord]:
    out = []
    for o in range(objects):
        for e in range(per_object):
            cls = classes[o % len(classes)]
            out.append(
                EpisodeRecord(
                    Path(f"/d/obj{o:03d}_{e}.mcap"), f"obj{o}_{e}", "slip", cls, f"obj{o:03d}", slip=e % 2
                )
            )
    return out


def test_random_splits_keep_test_objects_out_of_training() -> None:
    data = records(20, 4)
    splits = make_splits(data, "random:5", seed=3)
    assert len(splits) == 5
    test_sets = []
    for split in splits:
        train_objects = {r.object_id for r in split.train}
        val_objects = {r.object_id for r in split.val}
        test_objects = {r.object_id for r in split.test}
        assert test_objects and val_objects and train_objects
        assert not test_objects & train_objects
        assert not val_objects & train_objects
        assert not test_objects & val_objects
        assert len(split.train) + len(split.val) + len(split.test) == len(data)
        test_sets.append(frozenset(test_objects))
    assert len(set(test_sets)) > 1  # the K splits differ
    assert make_splits(data, "random:5", seed=3)[2].test == splits[2].test  # reproducible


def test_holdout_tests_on_the_class_and_validates_on_seen_ones() -> None:
    data = records(12, 3, classes=("apple", "kiwi", "lemon"))
    (split,) = make_splits(data, "holdout:kiwi")
    assert {r.object_class for r in split.test} == {"kiwi"}
    assert len(split.test) == 12
    assert "kiwi" not in {r.object_class for r in split.train + split.val}
    assert split.val and not set(split.val) & set(split.train)


def test_ratio_split_is_seven_to_one_with_its_validation_from_the_training_part() -> None:
    data = records(64, 1)
    (split,) = make_splits(data, "ratio:7:1")
    assert (len(split.train), len(split.val), len(split.test)) == (49, 7, 8)
    parts = [{r.path for r in part} for part in (split.train, split.val, split.test)]
    assert not parts[0] & parts[1] and not parts[0] & parts[2] and not parts[1] & parts[2]


@pytest.mark.parametrize("text", ["bogus", "random:x", "random:0", "ratio:1", "holdout:", "ratio:0:1"])
def test_bad_split_texts_are_refused(text: str) -> None:
    with pytest.raises(SplitError):
        parse_split(text)


def test_holdout_of_a_missing_class_names_the_classes() -> None:
    with pytest.raises(SplitError, match="apple"):
        make_splits(records(4, 2, classes=("apple",)), "holdout:kiwi")
