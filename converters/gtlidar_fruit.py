"""Fruit grasping and banana datasets (`gtlidar-fruit`), design/datasets.md section 2.

Layout: `<root>/<fruit>/labels.txt` ("<sample_dir> <status> <threshold>" per grasp) and
`<root>/<fruit>/<sample_dir>/{Grasping,Sliding}/{RealSense,Gelsight}/*.png`.
No timestamps are stored, so frames get 30 Hz times after a fixed base: pinch frame i is
frame number i, slide frame i is frame number (pinch count + 30 + i), i.e. the slide
starts one second after the last pinch frame. Both are the sorted-name index.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from converters.base import (
    CONVERTER_VERSION,
    IGNORED_ROOT_NAMES,
    ConvertedEpisode,
    EpisodeSource,
    check_image,
    inside_root,
    read_label_lines,
    safe_name,
)
from converters.export_layout import (
    FILES_PREFIX,
    LABEL_FILE,
    LABEL_FILE_NEWLINE,
    LABEL_LINE,
    LINE_NUMBER,
    export_layout,
)
from vtlog import __version__, contract, messages
from vtlog.episode_writer import EpisodeWriter
from vtlog.errors import SourceFormatError

NAME = "gtlidar-fruit"
LABEL_FILE_NAME = "labels.txt"
ACTIONS = (("pinch", "Grasping"), ("slide", "Sliding"))
FRAMES_PER_ACTION = 30  # the model samples pinch frames 0,3,...,21 and slide frames 8,11,...,29
SLIDE_GAP_FRAMES = 30  # one second between the last pinch frame and the first slide frame
STATUS_OUTCOMES = {0: "slip", 1: "safe", 2: "damage"}
FRUIT_CLASS_INDEX = {"apple": 0, "lemon": 1, "orange": 2, "plum": 3, "tomato": 4}


def _fruit_dirs(root: Path) -> list[Path]:
    return [
        d
        for d in sorted(root.iterdir())
        if d.is_dir() and d.name not in IGNORED_ROOT_NAMES and (d / LABEL_FILE_NAME).is_file()
    ]


class FruitConverter:
    """`gtlidar-fruit`: one episode per labels.txt line (a pinch, a slide, the outcome)."""

    name = NAME
    description = "<fruit>/labels.txt beside <fruit>/<sample>/{Grasping,Sliding}/{RealSense,Gelsight}/*.png"

    def detect(self, path: Path) -> bool:
        """A folder whose sub-folders hold labels.txt."""
        return path.is_dir() and bool(_fruit_dirs(path))

    def plan(self, src: Path) -> list[EpisodeSource]:
        """One EpisodeSource per label line; unreadable lines carry their `problem`."""
        root = src.resolve()
        fruits = _fruit_dirs(root)
        if not fruits:
            raise SourceFormatError(f"no <fruit>/{LABEL_FILE_NAME} folders", path=src)
        planned: list[EpisodeSource] = []
        for fruit_dir in fruits:
            label_file = fruit_dir / LABEL_FILE_NAME
            lines, ends_with_newline = read_label_lines(label_file)
            for number, line in lines:
                details = {
                    LABEL_FILE: label_file.relative_to(root).as_posix(),
                    LABEL_LINE: line,
                    LINE_NUMBER: str(number),
                    LABEL_FILE_NEWLINE: "true" if ends_with_newline else "false",
                }
                episode_id, source, problem = f"line{number}", details[LABEL_FILE], None
                files: tuple[str, ...] = ()
                try:
                    episode_id, source, files, parsed = self._plan_line(root, fruit_dir, number, line)
                    details.update(parsed)
                except SourceFormatError as err:
                    problem = str(err)
                planned.append(
                    EpisodeSource(
                        format=NAME,
                        root=str(root),
                        dataset=safe_name(root.name),
                        object=fruit_dir.name,
                        episode_id=episode_id,
                        kind="grasp",
                        source=source,
                        files=files,
                        details=details,
                        problem=problem,
                    )
                )
        return planned

    def _plan_line(
        self, root: Path, fruit_dir: Path, number: int, line: str
    ) -> tuple[str, str, tuple[str, ...], dict[str, str]]:
        label_file = fruit_dir / LABEL_FILE_NAME
        fields = line.rstrip("\r").split()
        if len(fields) != 3:
            raise SourceFormatError(
                f"expected '<sample_dir> <status> <threshold>', got {line!r}", path=label_file, line=number
            )
        sample_dir, status_text, threshold_text = fields
        try:
            status, _threshold = int(status_text), float(threshold_text)
        except ValueError as err:
            raise SourceFormatError(
                f"status must be an integer and threshold a number in {line!r}", path=label_file, line=number
            ) from err
        if status not in STATUS_OUTCOMES:
            raise SourceFormatError(
                f"unknown status {status} in {line!r} (0 slip, 1 safe, 2 damage)",
                path=label_file,
                line=number,
            )
        folder = inside_root(
            root, f"{fruit_dir.relative_to(root).as_posix()}/{sample_dir}", label_file=label_file, line=number
        )
        if not folder.is_dir():
            raise SourceFormatError(
                f"folder {folder.relative_to(root)} of this label line is missing",
                path=label_file,
                line=number,
            )
        files: list[str] = []
        counts: dict[str, str] = {}
        for phase, action in ACTIONS:
            camera_dir, tactile_dir = folder / action / "RealSense", folder / action / "Gelsight"
            camera = sorted(p.name for p in camera_dir.glob("*.png"))
            tactile = {p.name for p in tactile_dir.glob("*.png")}
            for name in camera:
                if name not in tactile:
                    raise SourceFormatError(
                        f"camera frame {camera_dir.relative_to(root) / name} has no tactile frame",
                        path=tactile_dir / name,
                    )
            extra = sorted(tactile.difference(camera))
            if extra:
                raise SourceFormatError(
                    f"tactile frame has no camera frame {camera_dir.relative_to(root) / extra[0]}",
                    path=tactile_dir / extra[0],
                )
            if len(camera) < FRAMES_PER_ACTION:
                raise SourceFormatError(
                    f"{phase} has {len(camera)} frames; the model window needs {FRAMES_PER_ACTION} "
                    "(pinch frames 0,3,...,21 and slide frames 8,...,29)",
                    path=camera_dir,
                )
            for name in camera:
                files.append((camera_dir / name).relative_to(root).as_posix())
                files.append((tactile_dir / name).relative_to(root).as_posix())
            counts[f"{phase}_frames"] = str(len(camera))
        parsed = {"sample_dir": sample_dir, "status": str(status), "threshold": threshold_text, **counts}
        episode_id = f"{fruit_dir.name}_{safe_name(sample_dir)}"
        return episode_id, folder.relative_to(root).as_posix(), tuple(files), parsed

    def convert(self, episode: EpisodeSource, out_path: Path, overwrite: bool = False) -> ConvertedEpisode:
        """Write the episode: pinch then slide frames (camera + GelSight), phases, the label."""
        if episode.problem:
            raise SourceFormatError(episode.problem)
        root, details = Path(episode.root), episode.details
        status, threshold = int(details["status"]), float(details["threshold"])
        pinch_count = int(details["pinch_frames"])
        names = {contract.REALSENSE_COLOR: [], contract.GELSIGHT_IMAGE: []}  # type: dict[str, list[str]]
        fruit = episode.object
        info = {
            "dataset": episode.dataset,
            "format": NAME,
            "object": fruit,
            "object_class": fruit,
            "object_class_index": str(FRUIT_CLASS_INDEX.get(fruit, -1)),
            "episode_id": episode.episode_id,
            "kind": "grasp",
            "source": episode.source,
            "converter_version": CONVERTER_VERSION,
            "vtlog_version": __version__,
            "outcome": STATUS_OUTCOMES[status],
            "force_threshold": details["threshold"],
            "frame_timing": f"pinch i -> frame i; slide i -> frame {pinch_count}+{SLIDE_GAP_FRAMES}+i (30 Hz)",
        }
        with EpisodeWriter(out_path, overwrite=overwrite) as writer:
            writer.add_metadata(contract.EPISODE_METADATA, info)
            files = iter(episode.files)
            first_frame = 0
            last_ns = 0
            for phase, _ in ACTIONS:
                count = int(details[f"{phase}_frames"])
                start_ns = contract.frame_time_ns(first_frame)
                last_ns = contract.frame_time_ns(first_frame + count - 1)
                writer.write(
                    contract.GRASP_PHASE,
                    messages.phase_segment(phase, start_ns, last_ns, count),
                    capture_ns=start_ns,
                )
                for index in range(count):
                    capture_ns = contract.frame_time_ns(first_frame + index)
                    for topic in (contract.REALSENSE_COLOR, contract.GELSIGHT_IMAGE):
                        name = next(files)
                        try:
                            data = (root / name).read_bytes()
                        except OSError as err:
                            raise SourceFormatError(f"cannot read: {err}", path=root / name) from err
                        check_image(data, "png", root / name)
                        names[topic].append(name)
                        writer.write_compressed_image(
                            topic,
                            data,
                            image_format="png",
                            frame_id=contract.FRAME_IDS[topic],
                            capture_ns=capture_ns,
                        )
                first_frame += count + SLIDE_GAP_FRAMES
            writer.write(
                contract.GRASP_LABEL,
                messages.GraspLabel(
                    outcome=status + 1, force_threshold=threshold, object_class=fruit, status_code=status
                ),
                capture_ns=last_ns,
            )
            source_record = {
                key: details[key] for key in (LABEL_FILE, LABEL_LINE, LINE_NUMBER, LABEL_FILE_NEWLINE)
            }
            for topic, topic_names in names.items():
                source_record[FILES_PREFIX + topic] = json.dumps(topic_names)
            writer.add_metadata(contract.SOURCE_METADATA, source_record)
        labels = {
            "outcome": STATUS_OUTCOMES[status],
            "status_code": status,
            "force_threshold": threshold,
            "object_class": fruit,
        }
        frames = {
            "camera": len(names[contract.REALSENSE_COLOR]),
            "gelsight": len(names[contract.GELSIGHT_IMAGE]),
        }
        return ConvertedEpisode(labels, info, frames)

    def export(self, episodes: Sequence[Path], out_dir: Path) -> list[Path]:
        """Rebuild <fruit>/labels.txt files and the image folders byte for byte."""
        return export_layout(episodes, out_dir, NAME)


CONVERTER = FruitConverter()
