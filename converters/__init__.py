"""Source formats -> episodes. One module per format; this registry picks one by name or
detects it from the folder. To add a format: write a module with a `CONVERTER` object that
follows `converters.base.Converter` (and `Exporter` if it can rebuild its source) and list
it in `_MODULES`."""

from __future__ import annotations

from importlib import import_module
from pathlib import Path

from converters.base import CONVERTER_VERSION, ConvertedEpisode, Converter, EpisodeSource, Exporter
from vtlog.errors import SourceFormatError

__all__ = [
    "CONVERTER_VERSION",
    "ConvertedEpisode",
    "Converter",
    "EpisodeSource",
    "Exporter",
    "available_formats",
    "detect_format",
    "get_converter",
    "get_exporter",
]

# Detection order matters only where layouts could overlap; the checks are disjoint today.
_MODULES = {
    "li2018-slip": "converters.li2018_slip",
    "gtlidar-fruit": "converters.gtlidar_fruit",
    "rosbag": "converters.rosbag",
}


def available_formats() -> list[str]:
    """Names accepted by `--format`."""
    return list(_MODULES)


def get_converter(name: str) -> Converter:
    """The converter of format `name`; SourceFormatError lists the known ones otherwise."""
    if name not in _MODULES:
        raise SourceFormatError(f"unknown format {name!r}; known formats: {', '.join(_MODULES)}")
    converter: Converter = import_module(_MODULES[name]).CONVERTER
    return converter


def get_exporter(name: str) -> Exporter:
    """The exporter of format `name` (formats that rebuild their source layout)."""
    converter = get_converter(name)
    if not isinstance(converter, Exporter):
        exportable = [n for n in _MODULES if isinstance(get_converter(n), Exporter)]
        raise SourceFormatError(f"format {name!r} cannot be exported; exportable: {', '.join(exportable)}")
    return converter


def detect_format(path: Path) -> Converter:
    """The one converter whose layout `path` matches; the error says what each expects."""
    if not path.exists():
        raise SourceFormatError("does not exist", path=path)
    matches = [get_converter(name) for name in _MODULES if get_converter(name).detect(path)]
    if len(matches) == 1:
        return matches[0]
    if matches:
        names = ", ".join(c.name for c in matches)
        raise SourceFormatError(f"matches several formats ({names}); pass --format", path=path)
    expected = "; ".join(f"{name}: {get_converter(name).description}" for name in _MODULES)
    raise SourceFormatError(f"matches no known source format. Expected one of — {expected}", path=path)
