"""Converting source datasets into episode folders: planning, parallel conversion, idempotent
re-runs and all-or-nothing writes.

Episodes are converted into a hidden staging folder inside OUT and moved into place only at the
end, so a failed run without `keep_going` leaves OUT (files and manifest) as it was. The move and
the manifest update happen under OUT's lock (`vtlog.locking`), merged with what other runs
committed meanwhile, so two runs into one OUT never lose each other's entries. A run first
removes what killed runs left (their staging folders and temporary files); its worker processes
die with it.
"""

from __future__ import annotations

import json
import os
import shutil
import traceback
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from pathlib import Path

from tqdm import tqdm

from converters import CONVERTER_VERSION, Converter, EpisodeSource, detect_format, get_converter
from converters.base import ConvertedEpisode, StreamShapes, image_format_of, read_source_image
from converters.errors import SourceFormatError
from vtlog.atomic import remove_stale_outputs, staging_path_for, write_text_atomic
from vtlog.episode import ManifestEntry, read_manifest, write_manifest
from vtlog.errors import VtlogError
from vtlog.executors.choice import LOCAL, ExecutorChoice
from vtlog.locking import FolderLock
from vtlog.runtime import die_with_parent

COMMIT_JOURNAL = ".vtlog-commit.json"


@dataclass(frozen=True)
class EpisodeFailure:
    """An episode that could not be converted, and why (the message names file and line)."""

    episode: str
    message: str

    def __str__(self) -> str:
        return f"{self.episode}: {self.message}"


@dataclass
class ConversionSummary:
    """What a `convert_sources` run did."""

    out_dir: Path
    converted: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: list[EpisodeFailure] = field(default_factory=list)
    kept_out: bool = False  # True when failures made the run write nothing
    cleaned: list[Path] = field(default_factory=list)  # what killed runs had left in OUT
    superseded: list[str] = field(default_factory=list)  # episodes their source no longer makes
    # Per source recording: how it was split, what was kept, dropped and inferred (rosbag).
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.failed

    def describe(self) -> str:
        """One line: converted / skipped / failed counts."""
        text = f"{len(self.converted)} converted, {len(self.skipped)} skipped (up to date), {len(self.failed)} failed"
        if self.kept_out:
            text += "; nothing written (use --keep-going to convert the others)"
        if self.cleaned:
            text += f"; removed {len(self.cleaned)} leftovers of killed runs"
        if self.superseded:
            count = len(self.superseded)
            which = (
                "1 episode its source no longer makes"
                if count == 1
                else f"{count} episodes their sources no longer make"
            )
            text += f"; removed {which} ({', '.join(self.superseded)})"
        return "\n".join((text, *self.notes))


@dataclass(frozen=True)
class _Task:
    converter: Converter
    source: EpisodeSource
    fingerprint: str


def plan_sources(
    sources: Sequence[str | Path],
    fmt: str | None = None,
    topic_map: Path | None = None,
    split: str | None = None,
    salvage: bool = False,
    gelsight_calibration: Path | None = None,
) -> list[tuple[Converter, EpisodeSource]]:
    """Every episode of every source, with the converter that reads it (`topic_map`, `split` and
    `salvage` configure rosbag sources)."""
    planned: list[tuple[Converter, EpisodeSource]] = []
    for src in map(Path, sources):
        if not src.exists():
            raise SourceFormatError("does not exist", path=src)
        converter = get_converter(fmt) if fmt else detect_format(src)
        # The rosbag-only options, each applied through the converter's with_<option> method.
        bag_options = (
            ("--topic-map", "with_topic_map", topic_map),
            ("--split", "with_split", split),
            ("--salvage", "with_salvage", True if salvage else None),
            ("--gelsight-calibration", "with_gelsight_calibration", gelsight_calibration),
        )
        for flag, method, value in bag_options:
            if value is None:
                continue
            configure = getattr(converter, method, None)
            if configure is None:
                raise VtlogError(f"{flag} applies to rosbag sources; {src} is {converter.name}")
            converter = configure(value)
        planned.extend((converter, episode) for episode in converter.plan(src))
    return planned


def _label(source: EpisodeSource) -> str:
    return source.output_name.removesuffix(".mcap")


def _check_unique_outputs(planned: Sequence[tuple[Converter, EpisodeSource]]) -> None:
    seen: dict[str, EpisodeSource] = {}
    for _, source in planned:
        other = seen.setdefault(source.output_name, source)
        if other is not source:
            raise SourceFormatError(
                f"two episodes would both be written to {source.output_name} "
                f"(from {other.root}/{other.source} and {source.root}/{source.source})"
            )


def _claimed_by_another_source(entry: ManifestEntry | None, source: EpisodeSource) -> str | None:
    """Why `source` may not replace the episode of `entry` (another dataset's, at the same path)."""
    if entry is None or entry.source_root == source.root:
        return None
    return (
        f"{entry.path} holds an episode of {entry.source_root}/{entry.source}; converting "
        f"{source.root}/{source.source} would replace it: convert into another folder or pass --force"
    )


def _tasks_to_run(
    planned: Sequence[tuple[Converter, EpisodeSource]],
    out_dir: Path,
    previous: dict[str, ManifestEntry],
    force: bool,
    summary: ConversionSummary,
) -> list[_Task]:
    """The episodes that need converting; the up-to-date ones and planning failures go to `summary`."""
    tasks: list[_Task] = []
    for converter, source in planned:
        name = source.output_name
        if source.problem:
            summary.failed.append(EpisodeFailure(_label(source), source.problem))
            continue
        claimed = None if force else _claimed_by_another_source(previous.get(name), source)
        if claimed:
            summary.failed.append(EpisodeFailure(_label(source), claimed))
            continue
        fingerprint = source.fingerprint()
        entry, target = previous.get(name), out_dir / name
        up_to_date = (
            entry is not None
            and target.is_file()
            and entry.fingerprint == fingerprint
            and entry.size_bytes == target.stat().st_size
        )
        if not force and up_to_date:
            summary.skipped.append(_label(source))
            continue
        if not force and entry is None and target.exists():
            summary.failed.append(
                EpisodeFailure(
                    _label(source), f"{target}: exists but is not in the manifest; pass --force to replace it"
                )
            )
            continue
        tasks.append(_Task(converter, source, fingerprint))
    return tasks


def convert_sources(
    sources: Sequence[str | Path],
    out: str | Path,
    fmt: str | None = None,
    *,
    jobs: int | None = None,
    keep_going: bool = False,
    force: bool = False,
    progress: bool = True,
    topic_map: Path | None = None,
    split: str | None = None,
    salvage: bool = False,
    gelsight_calibration: Path | None = None,
    executor: ExecutorChoice = LOCAL,
) -> ConversionSummary:
    """Convert every episode of `sources` into `out/<dataset>/<object>/<episode_id>.mcap` and
    update `out/manifest.jsonl`.

    `jobs` worker processes (default: CPU count), or one Ray task per episode with
    `executor` ray (`jobs` then caps the episodes converted at once, and the CPUs of a local
    Ray it starts). Episodes whose manifest fingerprint matches their sources are skipped
    unless `force`. Without `keep_going` the first failure stops
    the run and nothing is written; with it, the others are converted and the failures are
    listed. Whole-source errors (unknown layout, no label files) raise SourceFormatError.
    """
    out_dir = Path(out)
    if out_dir.exists() and not out_dir.is_dir():
        raise VtlogError("exists and is not a folder; choose another output folder", path=out_dir)
    executor.check_available()
    planned = plan_sources(sources, fmt, topic_map, split, salvage, gelsight_calibration)
    _check_unique_outputs(planned)
    summary = ConversionSummary(out_dir)
    summary.notes = list(
        dict.fromkeys(s.details["bag_summary"] for _, s in planned if "bag_summary" in s.details)
    )
    if out_dir.is_dir():
        with FolderLock(out_dir):
            finish_interrupted_commit(out_dir)
            summary.cleaned = remove_stale_outputs(out_dir)
    previous = {entry.path: entry for entry in read_manifest(out_dir)} if out_dir.is_dir() else {}
    tasks = _tasks_to_run(planned, out_dir, previous, force, summary)
    if summary.failed and not keep_going:
        summary.kept_out = True
        return summary
    if not tasks:
        _remove_superseded(planned, out_dir, summary)
        return summary
    created = not out_dir.exists()
    out_dir.mkdir(parents=True, exist_ok=True)
    staging = staging_path_for(out_dir, "convert")
    staging.mkdir()
    try:
        done = _run(tasks, staging, jobs, keep_going, progress, summary, executor)
        if summary.failed and not keep_going:
            summary.kept_out = True
        elif done:
            _commit(done, staging, out_dir, force, summary)
        if not summary.kept_out:
            _remove_superseded(planned, out_dir, summary)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
        if created and not any(out_dir.iterdir()):
            out_dir.rmdir()  # a run that wrote nothing leaves no empty folder behind
    return summary


def _commit(
    done: list[tuple[_Task, ConvertedEpisode]],
    staging: Path,
    out_dir: Path,
    force: bool,
    summary: ConversionSummary,
) -> None:
    """Under OUT's lock: merge with the manifest as it is now (another run may have committed
    meanwhile), move the converted episodes from staging into place, write the manifest."""
    with FolderLock(out_dir):
        entries = {entry.path: entry for entry in read_manifest(out_dir)}
        committing: list[ManifestEntry] = []
        for task, converted in sorted(done, key=lambda item: item[0].source.output_name):
            name = task.source.output_name
            claimed = None if force else _claimed_by_another_source(entries.get(name), task.source)
            if claimed:  # another run committed another dataset's episode here meanwhile
                summary.failed.append(EpisodeFailure(_label(task.source), claimed))
                continue
            committing.append(_entry(task, converted, (staging / name).stat().st_size))
            summary.converted.append(_label(task.source))
        # The journal first: a run killed between the moves and the manifest is finished by the next.
        write_text_atomic(
            out_dir / COMMIT_JOURNAL,
            json.dumps({"staging": staging.name, "entries": [asdict(e) for e in committing]}),
        )
        for entry in committing:
            target = out_dir / entry.path
            target.parent.mkdir(parents=True, exist_ok=True)
            (staging / entry.path).replace(target)
            entries[entry.path] = entry
        write_manifest(out_dir, entries.values())
        (out_dir / COMMIT_JOURNAL).unlink()


def _remove_superseded(
    planned: Sequence[tuple[Converter, EpisodeSource]], out_dir: Path, summary: ConversionSummary
) -> None:
    """Under OUT's lock: remove the episodes a source made before but no longer makes (a bag
    converted again with another --split, or replaced by a shorter recording), so OUT never holds
    the same grasp twice. Only for sources this run converted whole, without a failure."""
    if not out_dir.is_dir():
        return
    failed = {failure.episode for failure in summary.failed}
    made: dict[tuple[str, str], set[str]] = {}
    spoiled: set[tuple[str, str]] = set()
    for _, source in planned:
        key = (source.root, source.source)
        made.setdefault(key, set()).add(source.output_name)
        if source.problem or _label(source) in failed:
            spoiled.add(key)
    with FolderLock(out_dir):
        entries = {entry.path: entry for entry in read_manifest(out_dir)}
        gone = [
            path
            for path, entry in entries.items()
            if (key := (entry.source_root, entry.source)) in made
            and key not in spoiled
            and path not in made[key]
        ]
        if not gone:
            return
        for path in gone:
            (out_dir / path).unlink(missing_ok=True)
            del entries[path]
        write_manifest(out_dir, entries.values())
    summary.superseded.extend(sorted(gone))


def finish_interrupted_commit(out_dir: Path) -> list[str]:
    """Under OUT's lock: complete the commit of a run killed between moving its episodes into
    place and writing the manifest (its journal says which); returns the episodes it listed.
    An episode neither in place nor still staged is dropped (the next run converts it again)."""
    journal = out_dir / COMMIT_JOURNAL
    if not journal.is_file():
        return []
    try:
        record = json.loads(journal.read_text(encoding="utf-8"))
        staging = out_dir / str(record["staging"])
        pending = [ManifestEntry(**entry) for entry in record["entries"]]
    except (OSError, ValueError, TypeError, KeyError) as err:
        raise VtlogError(
            f"the journal of an interrupted conversion is unreadable ({err}); delete it", path=journal
        ) from err
    entries = {entry.path: entry for entry in read_manifest(out_dir)}
    finished: list[str] = []
    for entry in pending:
        target, staged = out_dir / entry.path, staging / entry.path
        if staged.is_file():
            target.parent.mkdir(parents=True, exist_ok=True)
            staged.replace(target)
        if target.is_file() and target.stat().st_size == entry.size_bytes:
            entries[entry.path] = entry
            finished.append(entry.path)
    write_manifest(out_dir, entries.values())
    journal.unlink()
    return finished


def _convert_one(task: _Task, staged: Path) -> tuple[ConvertedEpisode | None, str | None]:
    """Worker: convert one episode; failures come back as messages (tracebacks only for bugs)."""
    try:
        staged.parent.mkdir(parents=True, exist_ok=True)
        return task.converter.convert(task.source, staged, overwrite=False), None
    except VtlogError as err:
        return None, str(err)
    except Exception as err:  # a bug: report it with its traceback, keep the other episodes going
        return None, f"internal error {type(err).__name__}: {err}\n{traceback.format_exc()}"


def _run(
    tasks: list[_Task],
    staging: Path,
    jobs: int | None,
    keep_going: bool,
    progress: bool,
    summary: ConversionSummary,
    executor: ExecutorChoice = LOCAL,
) -> list[tuple[_Task, ConvertedEpisode]]:
    """Convert the tasks into `staging`; failures go to `summary`. Without `keep_going` the first
    failure stops the run."""
    workers = max(1, min(jobs or os.cpu_count() or 1, len(tasks)))
    done: list[tuple[_Task, ConvertedEpisode]] = []
    bar = tqdm(total=len(tasks), unit="episode", desc="convert", disable=not progress, leave=False)

    def record(task: _Task, result: tuple[ConvertedEpisode | None, str | None]) -> bool:
        bar.update()
        converted, problem = result
        if converted is None:
            summary.failed.append(EpisodeFailure(_label(task.source), problem or "failed"))
            return keep_going
        done.append((task, converted))
        return True

    try:
        if executor.is_ray:
            _run_on_ray(tasks, staging, jobs, executor, record)
            return done
        if workers == 1:  # in-process: no pickling, easy to debug
            for task in tasks:
                if not record(task, _convert_one(task, staging / task.source.output_name)):
                    break
            return done
        with ProcessPoolExecutor(
            max_workers=workers, initializer=die_with_parent, initargs=(os.getpid(),)
        ) as pool:
            pending: dict[Future[tuple[ConvertedEpisode | None, str | None]], _Task] = {
                pool.submit(_convert_one, task, staging / task.source.output_name): task for task in tasks
            }
            while pending:
                finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in finished:
                    if not record(pending.pop(future), future.result()):
                        for other in pending:
                            other.cancel()
                        return done
        return done
    finally:
        bar.close()


def _run_on_ray(
    tasks: list[_Task],
    staging: Path,
    jobs: int | None,
    executor: ExecutorChoice,
    record: Callable[[_Task, tuple[ConvertedEpisode | None, str | None]], bool],
) -> None:
    """The same `_convert_one` per episode as Ray tasks; the driver records and commits, so the
    run is as atomic and as resumable as a local one. Staging is given as an absolute path (a
    Ray worker's working folder is not the driver's)."""
    from vtlog.executors import ray_map, ray_session

    with ray_session(executor.ray_address, num_cpus=jobs):
        results = ray_map(
            _convert_one,
            [(task, staging.resolve() / task.source.output_name) for task in tasks],
            max_in_flight=jobs,
        )
        try:
            for task, result in zip(tasks, results, strict=False):
                if not record(task, result):
                    break
        finally:
            results.close()


def _entry(task: _Task, converted: ConvertedEpisode, size: int) -> ManifestEntry:
    source = task.source
    return ManifestEntry(
        path=source.output_name,
        format=source.format,
        dataset=source.dataset,
        object=source.object,
        episode_id=source.episode_id,
        kind=source.kind,
        source=source.source,
        source_root=source.root,
        fingerprint=task.fingerprint,
        converter_version=CONVERTER_VERSION,
        size_bytes=size,
        labels=converted.labels,
        frames=converted.frames,
        info=converted.info,
    )


def convert_all(
    sources: Sequence[Path],
    out: Path,
    *,
    jobs: int = 2,
    progress: bool = False,
    executor: ExecutorChoice = LOCAL,
) -> int:
    """Convert every episode of `sources` into `out` or raise a VtlogError naming the failures;
    returns the number of episodes converted (vtlog's demo and benchmarks call this through
    `vtlog.episode.conversion.ConvertSources` and `ConvertOn`)."""
    summary = convert_sources(sources, out, jobs=jobs, progress=progress, executor=executor)
    if not summary.ok:
        raise VtlogError("conversion failed: " + "; ".join(str(f) for f in summary.failed), path=out)
    return len(summary.converted)


def iter_failures(summary: ConversionSummary) -> Iterable[str]:
    """Failure lines for display."""
    for failure in summary.failed:
        yield str(failure)


def _read_and_check(root: str, files: tuple[str, ...]) -> int:
    shapes = StreamShapes()  # the same checks conversion makes, so the floor is fair
    for name in files:
        _, header = read_source_image(Path(root), name, image_format_of(name))
        shapes.check(str(Path(name).parent), header, name)
    return len(files)


def read_and_check_sources(sources: Sequence[str | Path], fmt: str | None = None, *, jobs: int = 2) -> int:
    """The conversion floor: read every image file of every planned episode and check it
    decodes, in `jobs` processes, one episode per task as `convert_sources` does; returns the
    number of images. For file-per-frame formats (li2018-slip, gtlidar-fruit)."""
    planned = [source for _, source in plan_sources(sources, fmt) if not source.problem]
    if any(source.format == "rosbag" for source in planned):
        raise VtlogError("the read-and-check floor is defined for file-per-frame datasets, not bags")
    if jobs == 1:
        return sum(_read_and_check(s.root, s.files) for s in planned)
    with ProcessPoolExecutor(max_workers=jobs, initializer=die_with_parent, initargs=(os.getpid(),)) as pool:
        return sum(pool.map(_read_and_check, [s.root for s in planned], [s.files for s in planned]))


__all__ = [
    "COMMIT_JOURNAL",
    "ConversionSummary",
    "EpisodeFailure",
    "convert_all",
    "convert_sources",
    "finish_interrupted_commit",
    "iter_failures",
    "plan_sources",
    "read_and_check_sources",
]
