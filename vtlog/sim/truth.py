"""The ground-truth sidecar of a synthesized dataset: ``<DIR>/vtlog_truth.json`` (+ arrays).

Format (``format: "vtlog-sim-truth"``, ``version: 1``)::

    {
      "format": "vtlog-sim-truth", "version": 1, "kind": "fruit"|"slip"|"rosbag",
      "seed": 0, "generator": "vtlog <version>",
      "outcome_codes": {"0": "slip", "1": "safe", "2": "damage"},
      "episodes": {
        "<source identity>": {
          "class": "apple", "category": "fruit", "class_index": 0,
          "instance": {latent parameters: stiffness_mpa, mass_kg, friction, size_mm, ...,
                       slip_limit, damage_limit},
          "safe_interval": [slip_limit, damage_limit or null],
          "threshold": 8.0, "outcome": "safe", "status": 1,
          "max_depth": {"<action>": [per-frame max depth, px], ...},
          "arrays": "vtlog_truth/<...>.npz",      # depth maps "<action>_depth" (T, H, W) float16
          ... kind-specific fields
        }
      }
    }

Source identities: fruit ``"<fruit>/<sample_dir>"``, slip ``"objectNNN/<width_id>"``,
rosbag ``"<recording name>#<grasp index>"``. The sidecar sits beside the dataset and is
never part of what a model reads.
"""

from __future__ import annotations

import json
import math
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from vtlog import __version__
from vtlog.sim.objects import OUTCOME_NAMES, SimulatorError

TRUTH_FILE = "vtlog_truth.json"
TRUTH_ARRAYS = "vtlog_truth"
FORMAT = "vtlog-sim-truth"
VERSION = 1
_ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)


def write_npz(path: Path, arrays: dict[str, npt.NDArray[Any]]) -> None:
    """Write a compressed .npz with fixed zip timestamps (np.savez stamps the wall clock)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    # Level 1: textured depth maps barely compress better at higher levels, at 3x the time.
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as archive:
        for name in sorted(arrays):
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_EPOCH)
            info.compress_type = zipfile.ZIP_DEFLATED
            # The per-entry level is private before Python 3.13 (public compress_level after).
            setattr(info, "compress_level" if hasattr(info, "compress_level") else "_compresslevel", 1)
            with archive.open(info, "w", force_zip64=True) as handle:
                array = arrays[name]
                # A Fortran-ordered array is kept so (its .npy says so): frame-major depth stacks
                # compress faster and smaller with the frame axis innermost (see slip_writer).
                if not array.flags.f_contiguous or array.flags.c_contiguous:
                    array = np.ascontiguousarray(array)
                np.lib.format.write_array(handle, array, allow_pickle=False)


def clean_json(value: Any) -> Any:
    """Round floats to 6 significant decimals and turn tuples/numpy values into JSON types."""
    if isinstance(value, dict):
        return {str(k): clean_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [clean_json(v) for v in value]
    if isinstance(value, np.generic):
        return clean_json(value.item())
    if isinstance(value, float):
        if not math.isfinite(value):
            return None
        return round(value, 6)
    return value


def write_truth(root: Path, kind: str, seed: int, episodes: dict[str, dict[str, Any]]) -> Path:
    """Write ``<root>/vtlog_truth.json`` with the episodes in the given order."""
    document = {
        "format": FORMAT,
        "version": VERSION,
        "kind": kind,
        "seed": seed,
        "generator": f"vtlog {__version__}",
        "outcome_codes": {str(i): name for i, name in enumerate(OUTCOME_NAMES)},
        "episodes": clean_json(episodes),
    }
    path = root / TRUTH_FILE
    path.write_text(json.dumps(document, indent=1, sort_keys=False) + "\n", encoding="utf-8")
    return path


def read_truth(root: str | Path) -> dict[str, Any]:
    """Read the sidecar of a synthesized dataset; raises SimulatorError when it is not one."""
    path = Path(root) / TRUTH_FILE
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SimulatorError(
            "no ground-truth sidecar here; was this written by `vtlog synth`?", path=path
        ) from None
    except json.JSONDecodeError as exc:
        raise SimulatorError(f"not valid JSON ({exc.msg})", path=path, line=exc.lineno) from None
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        raise SimulatorError(f"not a {FORMAT} document", path=path)
    if document.get("version") != VERSION:
        raise SimulatorError(
            f"unsupported truth version {document.get('version')!r} (expected {VERSION})", path=path
        )
    return document


def read_depth_maps(root: str | Path, record: dict[str, Any]) -> dict[str, npt.NDArray[np.float16]]:
    """The depth-map arrays of one episode record (keys like ``pinch_depth``)."""
    path = Path(root) / str(record["arrays"])
    try:
        with np.load(path, allow_pickle=False) as data:
            return {name: np.ascontiguousarray(data[name]) for name in data.files}
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise SimulatorError(f"cannot read depth maps ({exc})", path=path) from None
