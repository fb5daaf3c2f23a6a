"""Hostile episode files: records and chunks declaring gigabytes are refused before anything of
that size is allocated, images whose headers declare huge sizes are not decoded, frames of mixed
sizes are reported, and `validate` and `info` stay in bounded memory."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.episode_factory import encoded, write_test_episode
from tests.hostile_files import huge_png, run_measured, with_chunks_declaring, with_record_declaring
from vtlog.episode import Episode, EpisodeWriter, contract, validate_episode
from vtlog.episode.errors import EpisodeFileError
from vtlog.errors import VtlogError

MEMORY_LIMIT_MB = 500


@pytest.mark.parametrize(
    ("damage", "expected"),
    [
        (lambda data: with_chunks_declaring(data, 10 << 30), "above vtlog's limit"),
        (lambda data: with_record_declaring(data, 1 << 40), "record"),
    ],
)
def test_sizes_declared_in_gigabytes_are_refused_in_bounded_memory(
    tmp_path: Path, damage: object, expected: str
) -> None:
    source = tmp_path / "zstd.mcap"
    write_test_episode(source, frames_per_phase=8, compression="zstd")
    hostile = tmp_path / "hostile.mcap"
    hostile.write_bytes(damage(source.read_bytes()))  # type: ignore[operator]
    report = validate_episode(hostile)
    assert not report.ok and any(expected in p or "damaged" in p for p in report.problems), report.problems
    for command in (("validate", str(hostile)), ("info", str(hostile))):
        code, output, peak_mb = run_measured(*command)
        assert code == 1 and "Traceback" not in output, output
        assert peak_mb < MEMORY_LIMIT_MB, f"{command[0]}: {peak_mb} MB"


def test_an_image_declaring_a_huge_size_is_reported_not_decoded(tmp_path: Path) -> None:
    path = tmp_path / "huge.mcap"
    write_test_episode(path, frames_per_phase=8)
    hostile = tmp_path / "with_huge_frame.mcap"
    with EpisodeWriter(hostile) as writer:
        writer.copy_from(path)
        writer.write_compressed_image(
            contract.GELSIGHT_IMAGE, huge_png(15_000, 15_000), image_format="png", frame_id="gelsight",
            capture_ns=contract.frame_time_ns(7),
        )  # fmt: skip
    report = validate_episode(hostile)
    assert any("declares 15000x15000 pixels" in p for p in report.problems), report.problems
    [frame] = [f for f in Episode.open(hostile).frames("gelsight") if f.header().width == 15_000]
    with pytest.raises(VtlogError, match="refusing to decode it"):
        frame.image()
    code, output, peak_mb = run_measured("validate", str(hostile))
    assert code == 1 and "declares 15000x15000 pixels" in output and peak_mb < MEMORY_LIMIT_MB, (
        output,
        peak_mb,
    )


def test_frames_of_mixed_sizes_are_reported_by_validate_and_shown_by_info(tmp_path: Path) -> None:
    import numpy as np

    path = tmp_path / "mixed.mcap"
    write_test_episode(path, frames_per_phase=8)
    mixed = tmp_path / "mixed_sizes.mcap"
    odd = encoded(np.zeros((150, 201, 3), np.uint8), "png")
    with EpisodeWriter(mixed) as writer:
        writer.copy_from(path)
        writer.write_compressed_image(
            contract.GELSIGHT_IMAGE,
            odd,
            image_format="png",
            frame_id="gelsight",
            capture_ns=contract.frame_time_ns(30),
        )
    report = validate_episode(mixed)
    assert any(
        "frame is 201x150 png, 3 channels but the stream's first is 200x150" in p for p in report.problems
    )
    sizes = Episode.open(mixed).describe()["topics"][contract.GELSIGHT_IMAGE]["sizes"]
    assert sizes == {"200x150 png, 3 ch": 16, "201x150 png, 3 ch": 1}
    _, output, _ = run_measured("info", str(mixed))
    assert "MIXED: 16 x 200x150 png, 3 ch; 1 x 201x150 png, 3 ch" in output


def test_a_folder_is_not_an_episode(tmp_path: Path) -> None:
    with pytest.raises(EpisodeFileError, match="is a folder"):
        Episode.open(tmp_path)


def test_raw_images_without_pixels_are_reported(tmp_path: Path) -> None:
    import numpy as np

    path = tmp_path / "episode.mcap"
    write_test_episode(path, frames_per_phase=4, with_depth=False)
    empty = tmp_path / "empty_camera.mcap"
    with EpisodeWriter(empty) as writer:
        writer.copy_from(path, exclude_topics=frozenset({contract.REALSENSE_COLOR}))
        for frame in range(8):
            writer.write_raw_image(
                contract.REALSENSE_COLOR, np.zeros((0, 0, 3), np.uint8), encoding="rgb8",
                frame_id="camera_color", capture_ns=contract.frame_time_ns(frame),
            )  # fmt: skip
    report = validate_episode(empty)
    assert not report.ok and report.images_decoded == 8, report  # the 8 GelSight frames
    first = report.problems[0]
    assert first.startswith(f"{contract.REALSENSE_COLOR} message "), report.problems
    assert first.endswith(f"(log time {contract.frame_time_ns(0)}): image is 0x0: it has no pixels"), first
