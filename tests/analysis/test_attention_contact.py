"""Does the rollout mean something? On simulated grasps, with a tiny tactile-only TimeSformer
trained briefly, the spatial attention mass inside the true contact region of the tactile
frames (simulator depth > 0.05 px at the selected frames) should exceed its area share.

Measured (8 simulated apple/tomato grasps, 40 full-batch Adam steps at lr 3e-3 on every
(episode, candidate threshold) pair labelled from the true safe interval, qkv init x15):
mean mass 0.0673 vs mean area share 0.0669 (ratio 1.005). Untrained, x1 init trained for 20
epochs with `vtlog train`, and x5 init all gave ratio 1.000: a tiny model trained this briefly
keeps near-uniform attention and learns through the value path.

Re-measured with the last block's raw CLS spatial attention beside the rollout (ratio of mass
to area share, raw last block / rollout): lr 3e-3 x15 40 steps 1.015 / 1.014; lr 1e-2 x1
120 steps 1.000 / 1.000; 32 grasps, batch 8, lr 1e-2, 120 steps 1.002 / 1.001; plus a linear
probe regressing the true safe interval from the fused embedding (x15, 60-100 steps, lr 3e-3
or 1e-2) at most 1.027 / 1.011; all encoder weights x10 or patch embedding x10: 0.94-1.05 /
0.98-1.02. The raw attention is as uniform as the rollout, so the rollout's residual mixing
does not hide a signal. Where it is lost: at init the tactile CLS output barely depends on
the episode (std across 8 grasps 0.007 per dim, norm 5.6), because a contact patch's token
differs from a background patch's by less than background tokens differ among themselves
(layer-normed tokens: contact-background mean distance 0.51, background spread 1.15: marker
phase per patch, vignette, colour cast); the loss settles on the threshold prior within 40
steps and the attention logits get almost no gradient. No recipe within this test's runtime
budget (< 90 s on 2 cores: ~1 s per full-batch step on 8 grasps) was found; subtracting each
sequence's first (no-contact) frame from its frames, x15, 40 steps: 1.003 / 1.001 too.
Contact-position label (the model then needs the contact: a CLS token under uniform attention
sees the mean of the layer-normed patch tokens, in which the position embedding is a constant,
so only attention to the contact patches, or the weak layer-norm interaction, tells where it
is): the bare tiny TimeSformer encoder (tactile geometry) plus a linear readout of its CLS
embedding, trained on simulator GelSight frames rendered directly with GelSightRenderer (apple
and tomato instances, 4 sensor setups, contact centre drawn uniformly in x 35-165, y 25-125 px,
no shear), held-out 48 of 208 grasps, Adam on random mini-batches; mass/area ratio raw last
block / rollout over the held-out frames: quadrant label, 4 frames, max depth ~5.6 px (1 mm
closure), batch 32, lr 3e-3, 150 steps: loss 1.38 (chance), test accuracy 0.25, 1.000 / 1.000;
left/right label, max depth 8-14 px (contact ~16 % of the frame), 2 frames, batch 16, lr 1e-2,
120 steps: accuracy 0.65, 1.009 / 1.003; 1 frame, qkv x10, lr 3e-3, 160 steps: 0.50,
1.019 / 1.007; same with one sensor setup: 0.58, 1.023 / 1.008; qkv x5 and position
embedding x25: 0.50, 1.000 / 1.000; qkv x5, 400 steps: 0.50, 1.003 / 1.001; default init, lr
1e-3, 300 steps: 0.50, 1.000 / 1.000 (loss never clearly below 0.64). The contact is plain
in these frames (mean |change| 24 grey levels inside the contact, 2.7 outside), yet a few
hundred steps (the most this test can afford: ~0.3 s CPU per 16-frame step on 2 cores) do
not get the model off the chance plateau, so the attention never leaves uniform. The
assertion (mass at least 1.2 x area share) therefore fails today and is marked
xfail(strict): it turns into a failure the day a training recipe makes the model attend to
contact, so this file must then be updated.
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

CONTACT_DEPTH_PX = 0.05
CANDIDATES = np.arange(4.0, 17.0)


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="tiny briefly-trained models keep uniform attention (ratio 1.005)")
def test_tactile_attention_mass_in_contact_exceeds_area_share(tmp_path: Path) -> None:
    sim, out = tmp_path / "sim", tmp_path / "episodes"
    synthesize("fruit", sim, episodes=8, classes=["apple", "tomato"], seed=0, jobs=2, progress=False)
    convert_sources([sim], out, jobs=2, progress=False)
    truth = read_truth(sim)["episodes"]
    entries = read_manifest(out)

    torch.manual_seed(0)
    model = build_grasp_model("timesformer", "tiny", "tactile")
    with torch.no_grad():
        for name, parameter in model.named_parameters():
            if "qkv" in name:
                parameter.mul_(15.0)  # start from content-dependent attention
    pinch: list[torch.Tensor] = []
    slide: list[torch.Tensor] = []
    labels: list[list[int]] = []
    for entry in entries:
        inputs = model_inputs(Episode.open(out / entry.path), model).tensors()
        pinch_tactile, slide_tactile = inputs["pinch_tactile"], inputs["slide_tactile"]
        assert pinch_tactile is not None and slide_tactile is not None
        pinch.append(pinch_tactile)
        slide.append(slide_tactile)
        low, high = truth[entry.source]["safe_interval"]
        high = np.inf if high is None else high
        labels.append([0 if c < low else (2 if c > high else 1) for c in CANDIDATES])
    frames_p, frames_s, target = torch.cat(pinch), torch.cat(slide), torch.tensor(labels)
    thresholds = torch.tensor(CANDIDATES, dtype=torch.float32)
    optimiser = torch.optim.Adam(model.parameters(), lr=3e-3)
    model.train()
    for _ in range(40):
        logits = model.score_thresholds(model.embed(None, frames_p, None, frames_s), thresholds)
        loss = torch.nn.functional.cross_entropy(logits.reshape(-1, 3), target.reshape(-1))
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    model.eval()

    masses, areas = [], []
    for entry in entries:
        rollouts = episode_rollout(model, Episode.open(out / entry.path))
        depth_maps = read_depth_maps(sim, truth[entry.source])
        for name in ("pinch_tactile", "slide_tactile"):
            result = rollouts[name]
            depth = depth_maps[f"{name.split('_')[0]}_depth"]
            for k, index in enumerate(result.frame_indices):
                contact = depth[index].astype(np.float32) > CONTACT_DEPTH_PX
                if contact.any():
                    masses.append(pixel_attention(result.spatial[k], (200, 150))[contact].sum())
                    areas.append(contact.mean())
    assert len(masses) > 50
    assert np.mean(masses) > 1.2 * np.mean(areas), (np.mean(masses), np.mean(areas))
