"""Quick learning sanity checks: tiny models fit a tiny separable problem in seconds."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F  # noqa: N812

from vtlog.models import InputGeometry, build_grasp_model, build_slip_model

VISUAL = InputGeometry((32, 24), (16, 12))
TACTILE = InputGeometry((40, 30), (20, 15))


def _problem(n: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Outcome from tactile brightness vs threshold: bright contact + low threshold slips etc."""
    g = torch.Generator().manual_seed(0)
    level = torch.randint(0, 3, (n,), generator=g)
    visual = torch.rand(n, 4, 3, 24, 32, generator=g) * 255
    tactile = (
        level.float()[:, None, None, None, None] * 100 + torch.rand(n, 4, 3, 30, 40, generator=g) * 50
    ).clamp(0, 255)
    thresholds = torch.full((n,), 8.0)
    return visual, tactile, thresholds, level


@pytest.mark.parametrize("family", ["timesformer", "vivit", "cnn_lstm"])
def test_grasp_loss_decreases(family: str) -> None:
    torch.manual_seed(0)
    model = build_grasp_model(family, "tiny", visual=VISUAL, tactile=TACTILE, num_frames=4)  # type: ignore[arg-type]
    visual, tactile, thresholds, labels = _problem(24)
    optimiser = torch.optim.Adam(model.parameters(), lr=1e-3)
    losses = []
    for _ in range(40):
        optimiser.zero_grad()
        loss = F.cross_entropy(model(visual, tactile, visual, tactile, thresholds), labels)
        loss.backward()  # type: ignore[no-untyped-call]
        optimiser.step()
        losses.append(loss.item())
    assert losses[-1] < 0.5 * losses[0], losses
    model.eval()
    with torch.inference_mode():
        accuracy = (model(visual, tactile, visual, tactile, thresholds).argmax(-1) == labels).float().mean()
    assert accuracy >= 0.7  # chance is 1/3


def test_slip_loss_decreases() -> None:
    torch.manual_seed(0)
    model = build_slip_model("vivit", "tiny", "tactile", tactile=TACTILE, num_frames=4)
    _, tactile, _, level = _problem(16)
    labels = (level > 0).long()
    optimiser = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(30):
        optimiser.zero_grad()
        loss = F.cross_entropy(model(None, tactile), labels)
        loss.backward()  # type: ignore[no-untyped-call]
        optimiser.step()
        losses.append(loss.item())
    assert losses[-1] < 0.5 * losses[0], losses


def test_object_head_trains_without_touching_the_encoders() -> None:
    model = build_grasp_model(
        "vivit", "tiny", visual=VISUAL, tactile=TACTILE, num_frames=4, object_classes=("a", "b")
    )
    visual, tactile, _, level = _problem(8)
    before = {k: v.clone() for k, v in model.state_dict().items() if not k.startswith("object_head")}
    optimiser = torch.optim.Adam(model.parameters(), lr=1e-2)
    for _ in range(3):
        optimiser.zero_grad()
        logits = model.classify_object(model.embed(visual, tactile, visual, tactile))
        F.cross_entropy(logits, (level > 0).long()).backward()  # type: ignore[no-untyped-call]
        optimiser.step()
    after = model.state_dict()
    assert all(
        torch.equal(before[k], after[k]) for k in before if "running" not in k and "num_batches" not in k
    )
    assert model.object_head is not None
    assert model.object_head.fc1.weight.grad is not None
