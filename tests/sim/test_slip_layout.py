"""The slip layout is the Li et al. one: .dat lines, folders, file names, frame windows, labels."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import pytest

from vtlog.sim import read_truth

LINE = re.compile(
    r"^(\d+(?:\.\d)?) (fail|ok|slip|success) ([01]) (\d+) (\d+) (\d+) (\d{3}_\d{2}) (_s\d{2}_)$"
)
NAME = re.compile(r"^(external|gelsight|gelsight_lab)_imgw(\d{3}_\d{2})(_s\d{2}_)(\d{8})\.jpg$")


def _parse(root: Path) -> list[tuple[str, re.Match[str]]]:
    rows = []
    for dat in sorted(root.glob("object*_result.dat")):
        raw = dat.read_bytes()
        assert not raw.endswith(b"\n") and b"\r" not in raw and b"  " not in raw
        for line in raw.decode().split("\n"):
            match = LINE.match(line)
            assert match, (dat, line)
            rows.append((dat.name.removesuffix("_result.dat"), match))
    return rows


def test_real_sample_obeys_the_same_grammar(real_slip_sample: Path) -> None:
    # The patterns the synthetic data is checked with are the real files' grammar.
    rows = _parse(real_slip_sample)
    assert len(rows) == len(list(real_slip_sample.glob("object*/*_mm")))
    for path in real_slip_sample.glob("object*/*_mm/*.jpg"):
        assert NAME.match(path.name), path


def test_lines_folders_and_frames(slip_dataset: Path) -> None:
    rows = _parse(slip_dataset)
    assert len(rows) == 6
    assert {m.group(2) for _, m in rows} & {"fail", "ok"}
    assert {m.group(2) for _, m in rows} & {"slip", "success"}
    for obj, m in rows:
        width, text, label, start, end, key, width_id, session = m.groups()
        assert text in (("fail", "slip") if label == "0" else ("ok", "success"))
        assert round(float(width) * 100) == int(width_id.replace("_", ""))
        assert int(start) < int(key) - 5 and int(key) + 15 <= int(end)
        folder = slip_dataset / obj / f"{width_id}_mm"
        names = sorted(p.name for p in folder.iterdir())
        assert len(names) == 63
        for stream in ("external", "gelsight", "gelsight_lab"):
            frames = sorted(
                int(n[-12:-4])
                for n in names
                if NAME.match(n) and NAME.match(n).group(1) == stream  # type: ignore[union-attr]
            )
            assert frames == list(range(int(key) - 5, int(key) + 16))
            assert all(
                f"{stream}_imgw{width_id}{session}" in n for n in names if n.startswith(stream + "_imgw")
            )
        image = cv2.imread(str(folder / f"gelsight_imgw{width_id}{session}{int(key):08d}.jpg"))
        assert image.shape == (480, 640, 3)


def test_lab_stream_is_the_gelsight_frame_in_lab(slip_dataset: Path) -> None:
    path = next(slip_dataset.glob("object001/*_mm/gelsight_imgw*.jpg"))
    gel = cv2.imread(str(path))
    lab = cv2.imread(str(path.with_name(path.name.replace("gelsight_imgw", "gelsight_lab_imgw"))))
    diff = cv2.absdiff(cv2.cvtColor(gel, cv2.COLOR_BGR2Lab), lab)
    assert float(diff.mean()) < 3.0


def test_labels_follow_the_slip_limit(slip_dataset: Path) -> None:
    truth = read_truth(slip_dataset)["episodes"]
    rows = _parse(slip_dataset)
    assert set(truth) == {f"{obj}/{m.group(7)}" for obj, m in rows}
    for obj, m in rows:
        record = truth[f"{obj}/{m.group(7)}"]
        assert (
            int(m.group(3))
            == record["label"]
            == (0 if record["threshold"] < record["safe_interval"][0] else 1)
        )
        assert record["frames"][LIFT_KEY] == int(m.group(6))


LIFT_KEY = 5


@pytest.mark.parametrize("label", [0, 1])
def test_slip_moves_the_object_relative_to_the_fingers(label: int) -> None:
    import numpy as np

    from vtlog.sim.grasp import lift_window_states
    from vtlog.sim.objects import CATALOGUE, PX_PER_MM_GEL, draw_instance

    inst = draw_instance(CATALOGUE["bottle"], np.random.default_rng(1))
    hold = inst.slip_limit / (PX_PER_MM_GEL * inst.gel_share)
    closure = hold * (0.7 if label == 0 else 1.3)
    states = lift_window_states(inst, (100.0, 75.0), closure)
    relative = [s.camera.object_shift_mm[1] - s.camera.gripper_shift_mm for s in states]
    if label == 0:
        assert relative[-1] > 5.0
    else:
        assert max(abs(v) for v in relative) < 1e-9


def test_lift_depth_maps_read_back_in_c_order(slip_dataset: Path) -> None:
    # Stored frame axis innermost (Fortran order); read back as ordinary (T, H, W) stacks.
    import numpy as np

    from vtlog.sim import read_depth_maps

    for record in read_truth(slip_dataset)["episodes"].values():
        depth = read_depth_maps(slip_dataset, record)["lift_depth"]
        assert depth.flags.c_contiguous and depth.shape == (21, 150, 200)
        maxima = depth.reshape(21, -1).max(axis=1).astype(np.float32)
        assert np.allclose(maxima, record["max_depth"]["lift"], rtol=2e-3, atol=1e-3)
