"""Shared fixtures for the model tests: random raw-pixel frames in the paper's geometry."""

from __future__ import annotations

from collections.abc import Callable

import pytest
import torch
from torch import Tensor

from vtlog.models import InputGeometry


def random_frames(batch: int, frames: int, geometry: InputGeometry, seed: int = 0) -> Tensor:
    """(B, T, 3, H, W) uniform 0..255 floats, like raw camera pixels."""
    w, h = geometry.image_size
    generator = torch.Generator().manual_seed(seed)
    return torch.rand(batch, frames, 3, h, w, generator=generator) * 255


FrameMaker = Callable[..., Tensor]


@pytest.fixture
def make_frames() -> FrameMaker:
    """The `random_frames` function, for tests."""
    return random_frames


@pytest.fixture(autouse=True)
def _seeded() -> None:
    torch.manual_seed(0)
