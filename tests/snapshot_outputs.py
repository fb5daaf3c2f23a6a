"""Snapshot of everything vtlog writes for fixed inputs, to prove a refactor changes no byte.

Runs the CLI of the checkout it is started from (`python tests/snapshot_outputs.py` from the
repository root) on fixed seeds: `synth` (fruit, slip, rosbag sqlite3 and mcap), `convert` of all
of them (and of the real Li et al. sample when ../shared is present), `export` back to both
file layouts, a tiny `train`, and `replay`, `noise` and `attention` with the trained model. It writes
one JSON document: the sha256 of every file written, and for outputs that carry wall-clock
figures (replay reports, decision copies, training metrics) the parts that do not.

    python tests/snapshot_outputs.py --workdir /tmp/snap -o before.json   # on the old checkout
    python tests/snapshot_outputs.py --workdir /tmp/snap -o after.json    # on the new one
    python tests/snapshot_outputs.py --compare before.json after.json

Use the same --workdir for both runs: absolute paths end up inside checkpoint configs,
manifests and decision messages.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
REAL_SAMPLE = Path(
    os.environ.get("VTLOG_REAL_SAMPLE", REPO.parent / "shared" / "data" / "li2018-slip-sample")
)
# Outputs whose bytes hold wall-clock figures; their stable parts are compared instead.
TIMED_SUFFIXES = ("report.md", "report.json", "decisions.csv", "metrics.csv")
TIMED_FOLDERS = ("replay/episodes",)


def vtlog(*args: str, env: dict[str, str]) -> None:
    """Run the checkout's own CLI (cwd first on sys.path, ahead of any installed vtlog)."""
    command = [sys.executable, "-c", "from vtlog_cli.main import cli; cli()", *args]
    done = subprocess.run(command, cwd=REPO, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"vtlog {' '.join(args)} failed ({done.returncode}):\n{done.stdout}\n{done.stderr}")


def run_all(work: Path) -> None:
    # One torch thread: float sums then do not depend on the machine's load (default_threads).
    env = {**os.environ, "VTLOG_HOME": str(work / "home"), "VTLOG_CACHE": str(work / "cache"),
           "HOME": str(work / "home"), "RERUN_ANALYTICS": "0", "OMP_NUM_THREADS": "1"}  # fmt: skip
    src, episodes = work / "src", work / "episodes"
    vtlog("synth", "--kind", "fruit", "-o", str(src / "fruit"), "--episodes", "6", "--seed", "3",
          "--jobs", "2", env=env)  # fmt: skip
    vtlog("synth", "--kind", "slip", "-o", str(src / "slip"), "--episodes", "4", "--seed", "4", env=env)
    vtlog("synth", "--kind", "rosbag", "-o", str(src / "bags"), "--episodes", "2", "--seed", "5", env=env)
    vtlog("synth", "--kind", "rosbag", "-o", str(src / "bags_mcap"), "--episodes", "2", "--seed", "6",
          "--storage", "mcap", env=env)  # fmt: skip
    sources = [str(src / name) for name in ("fruit", "slip", "bags", "bags_mcap")]
    vtlog("convert", *sources, "-o", str(episodes), "-q", "--jobs", "2", env=env)
    if REAL_SAMPLE.is_dir():
        vtlog("convert", str(REAL_SAMPLE), "-o", str(work / "real"), "-q", env=env)
        vtlog(
            "export", str(work / "real"), "-o", str(work / "real_export"), "--format", "li2018-slip", env=env
        )
    vtlog("export", str(episodes), "-o", str(work / "export_fruit"), "--format", "gtlidar-fruit", env=env)
    vtlog("export", str(episodes), "-o", str(work / "export_slip"), "--format", "li2018-slip", env=env)
    run = work / "run"
    vtlog("train", "--task", "grasp", "--model", "vivit", "--preset", "tiny", "--data", str(episodes / "fruit"),
          "-o", str(run), "--epochs", "2", "--split", "ratio:2:1", "--no-progress", env=env)  # fmt: skip
    vtlog(
        "replay", str(episodes / "fruit"), "--model", str(run / "last"), "-o", str(work / "replay"), env=env
    )
    vtlog("noise", str(episodes / "fruit"), "--checkpoint", str(run / "last"), "-o", str(work / "noise"),
          "--repeats", "2", "--sigma", "50", "--episodes", "apple_sample_0000", env=env)  # fmt: skip
    vtlog("attention", str(episodes / "fruit"), "--checkpoint", str(run / "last"), "-o", str(work / "attention"),
          "--episodes", "apple_sample_0000", env=env)  # fmt: skip


def stable_replay(path: Path) -> Any:
    document = json.loads(path.read_text())
    run = document["run"]
    for key in ("wall_s",):
        run.pop(key, None)
    for entry in run["episodes"]:
        entry.pop("latency_ms", None)
    return {"episodes": run["episodes"], "failures": run["failures"], "thresholds": run["thresholds"]}


def snapshot(work: Path) -> dict[str, Any]:
    files: dict[str, str] = {}
    stable: dict[str, Any] = {}
    for path in sorted(p for p in work.rglob("*") if p.is_file()):
        relative = path.relative_to(work).as_posix()
        if relative.startswith(("cache/", "home/")):
            continue
        if relative.endswith(TIMED_SUFFIXES) or relative.startswith(TIMED_FOLDERS):
            if relative == "replay/report.json":
                stable[relative] = stable_replay(path)
            continue
        if path.name == "manifest.jsonl":  # fingerprints hold the sources' mtimes
            entries = [json.loads(line) for line in path.read_text().splitlines()]
            stable[relative] = [{k: v for k, v in entry.items() if k != "fingerprint"} for entry in entries]
            continue
        files[relative] = hashlib.sha256(content_of(path)).hexdigest()
    return {"files": files, "stable": stable}


def content_of(path: Path) -> bytes:
    """A file's bytes; for safetensors, its header parsed (the library writes metadata keys in a
    random order) and its tensor bytes; a training state's epoch history without its seconds."""
    data = path.read_bytes()
    if path.suffix != ".safetensors":
        return data
    size = int.from_bytes(data[:8], "little")
    parsed = json.loads(data[8 : 8 + size])
    facts = parsed.get("__metadata__", {}).get("vtlog")
    if facts is not None:
        document = json.loads(facts)
        for row in document.get("history", []):
            row.pop("seconds", None)  # wall clock, as in metrics.csv
        parsed["__metadata__"]["vtlog"] = document
    header = json.dumps(parsed, sort_keys=True).encode()
    return header + data[8 + size :]


def compare(before: Path, after: Path) -> int:
    a, b = json.loads(before.read_text()), json.loads(after.read_text())
    problems = 0
    for name in sorted(set(a["files"]) | set(b["files"])):
        if a["files"].get(name) != b["files"].get(name):
            problems += 1
            print(
                f"differs: {name} ({a['files'].get(name, 'absent')[:12]} vs {b['files'].get(name, 'absent')[:12]})"
            )
    for name in sorted(set(a["stable"]) | set(b["stable"])):
        if a["stable"].get(name) != b["stable"].get(name):
            problems += 1
            print(f"differs: {name} (stable content)")
    print(f"{len(a['files'])} vs {len(b['files'])} files compared; {problems} differences")
    return 1 if problems else 0


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--workdir", type=Path)
    parser.add_argument("-o", "--output", type=Path)
    parser.add_argument("--compare", nargs=2, type=Path)
    args = parser.parse_args()
    if args.compare:
        return compare(*args.compare)
    if args.workdir is None or args.output is None:
        parser.error("give --workdir and -o, or --compare BEFORE AFTER")
    shutil.rmtree(args.workdir, ignore_errors=True)
    args.workdir.mkdir(parents=True)
    run_all(args.workdir)
    args.output.write_text(json.dumps(snapshot(args.workdir), indent=1, sort_keys=True))
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
