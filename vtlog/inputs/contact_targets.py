"""The contact head's training targets, computed from the frames themselves: per patch of each
tactile frame, the share of its pixels in contact by the uncalibrated contact mask the converters
already use (`vtlog.gelsight.depth.uncalibrated_contact`: any colour channel changed by 12 grey
levels from the no-contact frame). No simulator truth: the same targets exist for every real
recording that keeps its no-contact frame."""

from __future__ import annotations

import numpy as np

from vtlog.gelsight.depth import uncalibrated_contact


def contact_shares(reference: np.ndarray, frames: np.ndarray, grid: tuple[int, int]) -> np.ndarray:
    """Frames (T, H, W, 3) uint8 against the no-contact `reference` (H, W, 3) -> the share of each
    patch in contact, (T, gh, gw) float32, for a grid of (gw, gh) patches across (W, H)."""
    gw, gh = grid
    height, width = reference.shape[:2]
    if height % gh or width % gw:
        raise ValueError(f"a {width}x{height} frame is not a whole number of {gw}x{gh} patches")
    shares = np.empty((len(frames), gh, gw), np.float32)
    for index, frame in enumerate(frames):
        mask = uncalibrated_contact(reference, frame).contact.astype(np.float32)
        shares[index] = mask.reshape(gh, height // gh, gw, width // gw).mean(axis=(1, 3))
    return shares


__all__ = ["contact_shares"]
