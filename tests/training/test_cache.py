"""The frame cache: epochs after the first decode nothing, also with worker processes."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

import vtlog.training.datasets
from vtlog.episode import Episode
from vtlog.errors import VtlogError
from vtlog.inputs.model_inputs import read_grasp_inputs
from vtlog.training.cache import FrameCache
from vtlog.training.datasets import GraspDataset, fill_cache, list_episodes, task_records


def dataset(folder: Path, cache: Path) -> GraspDataset:
    return GraspDataset(task_records(list_episodes(folder), "grasp", folder), cache=FrameCache(cache))


def test_second_epoch_decodes_nothing(grasp_folder: Path, tmp_path: Path) -> None:
    ds = dataset(grasp_folder, tmp_path / "cache")
    first = [ds[i] for i in range(len(ds))]
    assert ds.decodes == 3
    second = [ds[i] for i in range(len(ds))]
    assert ds.decodes == 3 and ds.cache is not None and ds.cache.hits == 3
    for a, b in zip(first, second, strict=True):
        for key in a:
            assert torch.equal(a[key], b[key])


def test_cached_arrays_equal_a_fresh_decode(grasp_folder: Path, tmp_path: Path) -> None:
    ds = dataset(grasp_folder, tmp_path / "cache")
    ds[0]
    sample = ds[0]  # from the cache
    fresh = read_grasp_inputs(Episode.open(ds.records[0].path)).frames
    assert sample["pinch_tactile"].shape == (8, 3, 150, 200)
    assert sample["slide_visual"].shape == (8, 3, 120, 160)
    assert np.array_equal(sample["slide_tactile"].numpy().transpose(0, 2, 3, 1), fresh["slide_tactile"])


def test_workers_read_the_cache_without_decoding(
    grasp_folder: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cache = tmp_path / "cache"
    loader = DataLoader(dataset(grasp_folder, cache), batch_size=2, num_workers=2)
    first = [b["pinch_visual"] for b in loader]
    entries = sorted(cache.glob("*.npz"))
    assert len(entries) == 3 and not list(cache.glob(".*"))  # no temporary file left

    def no_decode(*args: object, **kwargs: object) -> None:
        raise AssertionError("decoded an episode that is in the cache")

    # Forked workers inherit the patch: a decode in any worker fails the epoch.
    monkeypatch.setattr(vtlog.training.datasets, "read_grasp_inputs", no_decode)
    loader = DataLoader(dataset(grasp_folder, cache), batch_size=2, num_workers=2)
    second = [b["pinch_visual"] for b in loader]
    assert all(torch.equal(a, b) for a, b in zip(first, second, strict=True))


def test_a_rewritten_episode_misses_the_cache(grasp_folder: Path, tmp_path: Path) -> None:
    ds = dataset(grasp_folder, tmp_path / "cache")
    ds[0]
    path = ds.records[0].path
    stat = path.stat()
    os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000_000))
    ds[0]
    assert ds.decodes == 2


def test_filling_the_cache_in_processes_stores_what_decoding_gives(
    grasp_folder: Path, tmp_path: Path
) -> None:
    """`fill_cache` decodes in forked processes; the training process then decodes nothing and
    reads exactly what it would have decoded itself. A damaged episode is left for it to report."""
    filled = dataset(grasp_folder, tmp_path / "filled")
    serial = dataset(grasp_folder, tmp_path / "serial")
    one_job = dataset(grasp_folder, tmp_path / "one")
    (grasp_folder / "ep1.mcap").write_bytes((grasp_folder / "ep1.mcap").read_bytes()[:4000])  # cut short
    assert filled.uncached() == [0, 1, 2]
    assert fill_cache(filled, jobs=2) == 2
    assert filled.uncached() == [1] and filled.decodes == 0  # the work happened in the workers
    for index in (0, 2):
        ours, theirs = filled.arrays(index), serial.arrays(index)
        assert ours.keys() == theirs.keys() and all(np.array_equal(ours[k], theirs[k]) for k in ours)
    assert filled.decodes == 0 and serial.decodes == 2
    with pytest.raises(VtlogError, match=r"ep1\.mcap"):
        filled.arrays(1)  # the training process meets the damaged file and names it
    assert fill_cache(one_job, jobs=1) == 0 and one_job.uncached() == [0, 1, 2]  # one job: nothing to gain
