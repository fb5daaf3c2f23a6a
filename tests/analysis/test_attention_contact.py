"""Does the rollout mean something? On simulated grasps, a tiny tactile-only TimeSformer trained
briefly on outcome labels should put more of its rollout mass inside the true contact region
of the held-out grasps' tactile frames (simulator depth > 0.05 px at the selected frames) than
that region's share of the frame, and clearly more than the same region draws before contact.

Recipe: 32 simulated apple/tomato grasps, 24 to train and 8 held out; the model's input
centring set from the training frames (`vtlog.train.set_input_centres`, as `vtlog train`
does); Adam, lr 3e-3, 80 steps on random batches of 4 grasps x 13 candidate thresholds
labelled from the true safe interval; seeds 0, 1, 2. The rollout is the project's own
(`episode_rollout` on the converted episode files, `pixel_attention` to pixels).

Measured (mass in contact / contact area share, held-out grasps): 1.012, 0.891, 1.061 for
seeds 0, 1, 2; the pre-contact control 1.067, 0.863, 1.009. So this fails today and is
marked xfail(strict): it turns into a failure the day a recipe makes the model attend to
contact, and this file must then be updated.

What is known (see the closing note of issue 7 for the figures): before the transformers
centred their inputs, every recipe tried gave 1.00-1.03, because all-positive GelSight
pixels (mean ~0.67) give every patch token one shared offset that Adam grows (all kernel
weights move with one sign) until layer-normed tokens are alike and the embedding of a
trained model barely depends on the grasp; centring fixed that collapse (fused-embedding
spread across episodes 8x-55x larger after `vtlog train`), but not the uniform attention.
With a scalar centre of 0.70 instead of the per-channel training mean the same recipe gave
2.31 at seed 0, with 0.67 it gave 0.94: concentrated attention appears or not on such small
changes, which is not a result a test can rest on. The control matters: the simulator puts
the contact near the frame centre, so a content-blind centre bias would pass the first check.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from vtlog.analysis.attention import episode_rollout, pixel_attention
from vtlog.analysis.output_files import model_inputs
from vtlog.conversion import convert_sources
from vtlog.episode import Episode
from vtlog.manifest import read_manifest
from vtlog.models import build_grasp_model
from vtlog.sim import read_depth_maps, read_truth, synthesize
from vtlog.train import set_input_centres

CONTACT_DEPTH_PX = 0.05
CANDIDATES = np.arange(4.0, 17.0)
SEEDS = (0, 1, 2)
STEPS = 80
BATCH = 4


def _train_and_measure(
    seed: int, episodes: list[Episode], depths: list[dict[str, np.ndarray]], labels: torch.Tensor
) -> tuple[float, float]:
    """(mass / area share in contact, control ratio before contact) on the held-out grasps."""
    train = [i for i in range(len(episodes)) if i % 4 != 3]
    held_out = [i for i in range(len(episodes)) if i % 4 == 3]
    torch.manual_seed(seed)
    model = build_grasp_model("timesformer", "tiny", "tactile")
    inputs = [model_inputs(e, model).tensors() for e in episodes]
    pinch = torch.cat([x["pinch_tactile"] for x in inputs])  # type: ignore[misc]
    slide = torch.cat([x["slide_tactile"] for x in inputs])  # type: ignore[misc]
    samples = [{"pinch_tactile": pinch[i], "slide_tactile": slide[i]} for i in train]
    set_input_centres(model, samples, torch.Generator().manual_seed(seed))  # type: ignore[arg-type]
    thresholds = torch.tensor(CANDIDATES, dtype=torch.float32)
    optimiser = torch.optim.Adam(model.parameters(), lr=3e-3)
    rng = np.random.default_rng(seed)
    model.train()
    for _ in range(STEPS):
        batch = torch.from_numpy(rng.choice(train, size=BATCH, replace=False))
        logits = model.score_thresholds(model.embed(None, pinch[batch], None, slide[batch]), thresholds)
        loss = torch.nn.functional.cross_entropy(logits.reshape(-1, 3), labels[batch].reshape(-1))
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    model.eval()

    masses, areas, control, control_areas = [], [], [], []
    for i in held_out:
        rollouts = episode_rollout(model, episodes[i])
        for name in ("pinch_tactile", "slide_tactile"):
            result = rollouts[name]
            depth = depths[i][f"{name.split('_')[0]}_depth"].astype(np.float32)
            final_contact = depth[result.frame_indices[-1]] > CONTACT_DEPTH_PX
            for k, index in enumerate(result.frame_indices):
                contact = depth[index] > CONTACT_DEPTH_PX
                pixels = pixel_attention(result.spatial[k], (200, 150))
                if contact.any():
                    masses.append(pixels[contact].sum())
                    areas.append(contact.mean())
                elif name == "pinch_tactile" and final_contact.any():
                    control.append(pixels[final_contact].sum())
                    control_areas.append(final_contact.mean())
    assert len(masses) > 50 and len(control) > 5
    return float(np.mean(masses) / np.mean(areas)), float(np.mean(control) / np.mean(control_areas))


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="briefly trained tiny models keep near-uniform attention (ratio ~1.0)")
def test_tactile_attention_mass_in_contact_exceeds_area_share(tmp_path: Path) -> None:
    sim, out = tmp_path / "sim", tmp_path / "episodes"
    synthesize("fruit", sim, episodes=32, classes=["apple", "tomato"], seed=0, jobs=2, progress=False)
    convert_sources([sim], out, jobs=2, progress=False)
    truth = read_truth(sim)["episodes"]
    entries = read_manifest(out)
    episodes = [Episode.open(out / entry.path) for entry in entries]
    depths = [read_depth_maps(sim, truth[entry.source]) for entry in entries]
    labels = []
    for entry in entries:
        low, high = truth[entry.source]["safe_interval"]
        high = np.inf if high is None else high
        labels.append([0 if c < low else (2 if c > high else 1) for c in CANDIDATES])
    target = torch.tensor(labels)

    measured = [_train_and_measure(seed, episodes, depths, target) for seed in SEEDS]
    ratios = [m[0] for m in measured]
    controls = [m[1] for m in measured]
    report = f"contact ratios {np.round(ratios, 3)}, pre-contact controls {np.round(controls, 3)}"
    # Over the seeds, the mass in the contact is well above its area share ...
    assert np.mean(ratios) > 1.3, report
    # ... and the same region before contact draws clearly less: it is the contact, not the place.
    assert np.mean(ratios) > np.mean(controls) + 0.3, report
