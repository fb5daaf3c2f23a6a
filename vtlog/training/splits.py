"""Train/validation/test splits of a dataset's episodes, as the paper's experiments use them.

Split texts (`--split`):
- `holdout:CLASS` leave-one-class-out: test on every episode of CLASS (e.g. kiwi); the
  validation set is drawn from the seen classes' episodes (1 in 8).
- `random:K` K random object-level splits (Li et al. slip detection): per split about 20% of
  the objects are test objects and 10% validation objects, never seen in training.
- `ratio:A:B` a random episode-level split A:B into train and test (the banana set's 7:1);
  the validation set is 1 in 8 of the training part, so nothing is chosen on the test grasps
  (before 2026-12-25 the test part also served as the validation set). `ratio:A:B:C` gives
  train:val:test.
Every split is a pure function of the records and the seed.
"""

from __future__ import annotations

import random
from collections.abc import Sequence
from dataclasses import dataclass

from vtlog.training.datasets import EpisodeRecord
from vtlog.training.errors import SplitError

DEFAULT_SPLIT = "ratio:8:1:1"
HOLDOUT_VALIDATION_SHARE = 1 / 8
RANDOM_TEST_SHARE = 0.2
RANDOM_VALIDATION_SHARE = 0.1


@dataclass(frozen=True)
class SplitSpec:
    """A parsed split text."""

    kind: str  # "holdout", "random" or "ratio"
    holdout: str | None = None
    count: int = 1
    ratio: tuple[int, ...] = ()

    @property
    def text(self) -> str:
        """The split text this spec was parsed from (normalised)."""
        if self.kind == "holdout":
            return f"holdout:{self.holdout}"
        if self.kind == "random":
            return f"random:{self.count}"
        return "ratio:" + ":".join(str(r) for r in self.ratio)


@dataclass(frozen=True)
class Split:
    """One train/validation/test partition (lists of records)."""

    name: str
    train: list[EpisodeRecord]
    val: list[EpisodeRecord]
    test: list[EpisodeRecord]


_USAGE = "use holdout:CLASS (e.g. holdout:kiwi), random:K (e.g. random:5) or ratio:A:B[:C] (e.g. ratio:7:1)"


def parse_split(text: str) -> SplitSpec:
    """Parse a split text; SplitError with the accepted forms on anything else."""
    kind, _, rest = text.strip().partition(":")
    if kind == "holdout" and rest:
        return SplitSpec("holdout", holdout=rest)
    if kind == "random":
        try:
            count = int(rest)
        except ValueError:
            raise SplitError(f"split {text!r}: K in random:K must be a whole number; {_USAGE}") from None
        if count < 1:
            raise SplitError(f"split {text!r}: K must be at least 1")
        return SplitSpec("random", count=count)
    if kind == "ratio":
        try:
            parts = tuple(int(p) for p in rest.split(":"))
        except ValueError:
            raise SplitError(f"split {text!r}: ratio parts must be whole numbers; {_USAGE}") from None
        if len(parts) not in (2, 3) or any(p < 0 for p in parts) or parts[0] == 0 or parts[-1] == 0:
            raise SplitError(f"split {text!r}: give 2 or 3 positive parts (train:test or train:val:test)")
        return SplitSpec("ratio", ratio=parts)
    raise SplitError(f"unknown split {text!r}; {_USAGE}")


def _take_share(items: list[str], share: float) -> int:
    """At least one, and leave at least one."""
    return min(max(1, round(len(items) * share)), len(items) - 1)


def make_splits(records: Sequence[EpisodeRecord], spec: SplitSpec | str, seed: int = 0) -> list[Split]:
    """The partitions a split spec gives over `records` (one, or K for random:K)."""
    if isinstance(spec, str):
        spec = parse_split(spec)
    ordered = sorted(records, key=lambda r: str(r.path))
    if spec.kind == "holdout":
        classes = sorted({r.object_class for r in ordered})
        if spec.holdout not in classes:
            raise SplitError(
                f"split {spec.text!r}: no episodes of class {spec.holdout!r}; classes here: {', '.join(classes)}"
            )
        test = [r for r in ordered if r.object_class == spec.holdout]
        seen = [r for r in ordered if r.object_class != spec.holdout]
        if len(seen) < 2:
            raise SplitError(f"split {spec.text!r}: needs at least 2 episodes of the other classes")
        random.Random(seed).shuffle(seen)
        n_val = min(max(1, round(len(seen) * HOLDOUT_VALIDATION_SHARE)), len(seen) - 1)
        return [Split(spec.text, train=seen[n_val:], val=seen[:n_val], test=test)]
    if spec.kind == "random":
        objects = sorted({r.object_id for r in ordered})
        if len(objects) < 3:
            raise SplitError(
                f"split {spec.text!r}: object-level splits need at least 3 objects, found {len(objects)}"
            )
        splits = []
        for k in range(spec.count):
            shuffled = list(objects)
            random.Random(seed * 1000 + k).shuffle(shuffled)
            n_test = _take_share(shuffled, RANDOM_TEST_SHARE)
            n_val = min(max(1, round(len(shuffled) * RANDOM_VALIDATION_SHARE)), len(shuffled) - n_test - 1)
            test_objects = set(shuffled[:n_test])
            val_objects = set(shuffled[n_test : n_test + n_val])
            splits.append(
                Split(
                    f"split_{k}",
                    train=[r for r in ordered if r.object_id not in test_objects | val_objects],
                    val=[r for r in ordered if r.object_id in val_objects],
                    test=[r for r in ordered if r.object_id in test_objects],
                )
            )
        return splits
    # ratio
    shuffled_records = list(ordered)
    random.Random(seed).shuffle(shuffled_records)
    parts = spec.ratio
    total = sum(parts)
    n = len(shuffled_records)
    if n < len(parts):
        raise SplitError(f"split {spec.text!r}: {n} episodes cannot fill {len(parts)} parts")
    n_test = max(1, round(n * parts[-1] / total))
    if len(parts) == 3:
        n_val = max(1, round(n * parts[1] / total)) if parts[1] else 0
        n_train = n - n_test - n_val
        if n_train < 1:
            raise SplitError(f"split {spec.text!r}: {n} episodes leave none for training")
        train = shuffled_records[:n_train]
        val = shuffled_records[n_train : n_train + n_val]
        test = shuffled_records[n_train + n_val :]
        return [Split(spec.text, train=train, val=val or test, test=test)]
    # train:test: the validation grasps are the training part's last eighth (the test part is
    # the same grasps as before this split had a validation part of its own).
    seen = shuffled_records[: n - n_test]
    if len(seen) < 2:
        raise SplitError(f"split {spec.text!r}: {n} episodes leave too few for training and validation")
    n_val = min(max(1, round(len(seen) * HOLDOUT_VALIDATION_SHARE)), len(seen) - 1)
    return [Split(spec.text, train=seen[:-n_val], val=seen[-n_val:], test=shuffled_records[n - n_test :])]


__all__ = ["DEFAULT_SPLIT", "Split", "SplitError", "SplitSpec", "make_splits", "parse_split"]
