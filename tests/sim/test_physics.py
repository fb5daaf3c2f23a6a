"""The physical model: balanced outcomes on each class's grid, hardness order, consistency."""

from __future__ import annotations

import numpy as np
import pytest

from vtlog.sim.objects import CATALOGUE, FRUITS, SimulatorError, draw_instance, object_class


def _instances(name: str, count: int = 600) -> list:  # type: ignore[type-arg]
    rng = np.random.default_rng(11)
    return [draw_instance(CATALOGUE[name], rng) for _ in range(count)]


@pytest.mark.parametrize("name", [*FRUITS, "banana"])
def test_grid_outcomes_are_balanced(name: str) -> None:
    rng = np.random.default_rng(3)
    grid = CATALOGUE[name].grid.values()
    counts = np.zeros(3)
    for inst in _instances(name):
        counts[inst.outcome(float(rng.choice(grid)))] += 1
    shares = counts / counts.sum()
    assert shares.min() > 0.15, (name, shares)
    assert shares.max() < 0.55, (name, shares)


def test_paper_grids() -> None:
    assert CATALOGUE["apple"].grid.values() == [float(v) for v in range(4, 17)]
    assert CATALOGUE["orange"].grid.values() == [4.0 + 0.5 * i for i in range(13)]
    assert CATALOGUE["banana"].grid.values() == [3.0 + 0.5 * i for i in range(8)]


def test_apple_hardest_orange_softest() -> None:
    medians = {name: float(np.median([i.damage_limit for i in _instances(name, 300)])) for name in FRUITS}
    assert max(medians, key=medians.__getitem__) == "apple"
    assert min(medians, key=medians.__getitem__) == "orange"
    stiffness = {name: CATALOGUE[name].stiffness_mpa for name in FRUITS}
    assert max(stiffness, key=stiffness.__getitem__) == "apple"
    assert min(stiffness, key=stiffness.__getitem__) == "orange"


def test_outcome_follows_the_safe_interval() -> None:
    for inst in _instances("tomato", 50):
        low, high = inst.safe_interval
        for t in np.linspace(2.0, 14.0, 49):
            expected = 0 if t < low else (2 if high is not None and t > high else 1)
            assert inst.outcome(float(t)) == expected


def test_rigid_objects_never_damage() -> None:
    for inst in _instances("can", 50):
        assert inst.damage_limit is None
        assert inst.outcome(100.0) == 1


def test_gel_depth_grows_faster_on_stiffer_objects() -> None:
    apple = draw_instance(CATALOGUE["apple"], np.random.default_rng(0))
    orange = draw_instance(CATALOGUE["orange"], np.random.default_rng(0))
    assert apple.gel_depth_px(1.0) > orange.gel_depth_px(1.0)


def test_unknown_class_names_the_known_ones() -> None:
    with pytest.raises(SimulatorError, match="known classes: apple"):
        object_class("durian")
