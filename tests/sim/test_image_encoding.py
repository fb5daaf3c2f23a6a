"""The simulator's PNG encoding: smaller than OpenCV's defaults on its own frames (PNG is lossless,
so the pixels, and everything trained on them, are the same)."""

from __future__ import annotations

from pathlib import Path

import cv2

from vtlog.sim import fruit_writer


def test_simulated_pngs_decode_to_their_pixels_and_are_smaller_than_the_default(tmp_path: Path) -> None:
    (job,) = fruit_writer.plan(["apple"], 1, seed=0)
    fruit_writer.run(job, tmp_path)
    for stream in ("RealSense", "Gelsight"):
        files = sorted(tmp_path.glob(f"apple/*/Grasping/{stream}/*.png"))[:5]
        assert files
        ours = sum(f.stat().st_size for f in files)
        frames = [cv2.imread(str(f), cv2.IMREAD_UNCHANGED) for f in files]
        default = sum(len(cv2.imencode(".png", frame)[1]) for frame in frames)
        assert ours < 0.98 * default, (stream, ours, default)
