"""Rebuilding a file-per-frame source layout from episodes (shared by li2018-slip and
gtlidar-fruit): every image back under its recorded name, every label file line by line."""

from __future__ import annotations

import json
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

from converters.base import rebuild_label_file, write_new_file
from vtlog import contract
from vtlog.episode import Episode
from vtlog.errors import SourceFormatError

# vtlog.source keys (the contract between these converters and their exporters).
LABEL_FILE = "label_file"  # label file path relative to the dataset root
LABEL_LINE = "label_line"  # the verbatim line (without its newline)
LINE_NUMBER = "line_number"  # 1-based
LABEL_FILE_NEWLINE = "label_file_ends_with_newline"  # "true" | "false"
FILES_PREFIX = "files:"


def export_layout(episodes: Sequence[Path], out_dir: Path, format_name: str) -> list[Path]:
    """Write the images and label files of `episodes` (all of `format_name`) under `out_dir`."""
    written: list[Path] = []
    labels: dict[str, dict[int, str]] = defaultdict(dict)
    newline: dict[str, bool] = {}
    for path in episodes:
        episode = Episode.open(path)
        if episode.info.get("format") != format_name:
            raise SourceFormatError(
                f"is a {episode.info.get('format', 'unknown')!r} episode, not {format_name!r}", path=path
            )
        source = episode.metadata.get(contract.SOURCE_METADATA, {})
        for key, value in sorted(source.items()):
            if not key.startswith(FILES_PREFIX):
                continue
            topic, names = key[len(FILES_PREFIX) :], json.loads(value)
            payloads = [bytes(m.message.data) for m in episode.messages(topic)]
            if len(payloads) != len(names):
                raise SourceFormatError(
                    f"{topic} holds {len(payloads)} frames but {len(names)} source names", path=path
                )
            for name, data in zip(names, payloads, strict=True):
                target = out_dir / name
                write_new_file(target, data, out_dir)
                written.append(target)
        try:
            label_file = source[LABEL_FILE]
            number = int(source[LINE_NUMBER])
            labels[label_file][number] = source[LABEL_LINE]
            newline[label_file] = source[LABEL_FILE_NEWLINE] == "true"
        except (KeyError, ValueError) as err:
            raise SourceFormatError(
                f"has no usable {contract.SOURCE_METADATA} label record", path=path
            ) from err
    for label_file, lines in sorted(labels.items()):
        target = out_dir / label_file
        write_new_file(target, rebuild_label_file(lines, newline[label_file]), out_dir)
        written.append(target)
    return written
