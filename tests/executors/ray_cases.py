"""`--executor ray`: the same conversion and replay as the local path, byte for byte, on a local
Ray started by the test (2 CPUs); a worker killed mid-job is retried; a job's own error comes
back as itself.

Not collected by the suite itself: tests/executors/test_ray_executor.py runs this module in a
pytest process of its own, so whatever Ray's C++ core does when that process's session ends
cannot end the whole test run (it once ended a CI run silently, after every case here passed)."""

from __future__ import annotations

import hashlib
from collections.abc import Iterator
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from converters.pipeline import convert_sources
from tests.converters.source_fixtures import make_fruit_dataset, make_li_dataset
from tests.executors.crashing_jobs import Squarer, die_on_first_attempt, raise_value_error, record_span
from vtlog.episode import Episode, contract
from vtlog.executors import ExecutorChoice, ray_actor_map, ray_map, ray_session
from vtlog.executors.ray_backend import RETRIES
from vtlog.models import build_grasp_model, checkpoint_config, save_checkpoint
from vtlog.replay.engine import replay_episodes
from vtlog_cli.main import cli

pytest.importorskip("ray", reason="the Ray executor needs the ray extra: pip install 'vtlog[ray]'")

RAY = ExecutorChoice("ray")
FRAME = "apple/1/Grasping/Gelsight/0003.png"  # one GelSight frame of the first apple grasp
OBJECTS = ["apple", "lemon", "orange", "plum", "tomato"]


@pytest.fixture(scope="module", autouse=True)
def local_ray(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """One local Ray of 2 CPUs for the module (vtlog's commands use a running session as it is)."""
    with ray_session(num_cpus=2):
        yield


def tree_digest(root: Path) -> dict[str, str]:
    return {
        str(path.relative_to(root)): hashlib.sha256(path.read_bytes()).hexdigest()
        for path in sorted(root.rglob("*"))
        if path.is_file() and not path.name.startswith(".vtlog")
    }


def test_convert_on_ray_writes_the_same_bytes_and_manifest_as_locally(tmp_path: Path) -> None:
    sources = [
        make_fruit_dataset(tmp_path / "fruit", {"apple": 2, "plum": 2}),
        make_li_dataset(tmp_path / "li"),
    ]
    local = convert_sources(sources, tmp_path / "local", jobs=2, progress=False)
    on_ray = convert_sources(sources, tmp_path / "ray", jobs=2, progress=False, executor=RAY)
    assert local.ok and on_ray.ok and sorted(local.converted) == sorted(on_ray.converted)
    assert len(on_ray.converted) >= 6
    assert tree_digest(tmp_path / "local") == tree_digest(tmp_path / "ray")  # episodes and manifest.jsonl
    # A rerun converts only what is missing: here nothing, then the one episode removed.
    assert not convert_sources(sources, tmp_path / "ray", progress=False, executor=RAY).converted
    removed = next((tmp_path / "ray").rglob("*.mcap"))
    removed.unlink()
    again = convert_sources(sources, tmp_path / "ray", progress=False, executor=RAY)
    assert len(again.converted) == 1 and tree_digest(tmp_path / "local") == tree_digest(tmp_path / "ray")
    result = CliRunner().invoke(
        cli,
        [
            "convert",
            *map(str, sources),
            "-o",
            str(tmp_path / "cli"),
            "-q",
            "--executor",
            "ray",
            "--jobs",
            "2",
        ],
    )
    assert result.exit_code == 0, result.output
    assert tree_digest(tmp_path / "local") == tree_digest(tmp_path / "cli")


def test_an_episode_that_fails_on_ray_is_reported_with_the_local_message(tmp_path: Path) -> None:
    source = make_fruit_dataset(tmp_path / "fruit", {"apple": 2})
    (source / FRAME).write_bytes(b"not an image")
    local = convert_sources([source], tmp_path / "local", jobs=2, keep_going=True, progress=False)
    on_ray = convert_sources([source], tmp_path / "ray", keep_going=True, progress=False, executor=RAY)
    assert len(local.failed) == len(on_ray.failed) == 1
    assert str(local.failed[0]).replace(str(tmp_path / "local"), "") == str(on_ray.failed[0]).replace(
        str(tmp_path / "ray"), ""
    )
    assert len(on_ray.converted) == len(local.converted) == 1
    stopped = convert_sources([source], tmp_path / "stopped", progress=False, executor=RAY)
    assert stopped.failed and stopped.kept_out and not (tmp_path / "stopped").exists()  # nothing half-written


def test_replay_on_ray_actors_gives_the_same_decisions_and_copies(tmp_path: Path) -> None:
    from tests.episode_factory import write_test_episode

    torch.manual_seed(0)
    model = build_grasp_model("vivit", "tiny", "visual_tactile", object_classes=OBJECTS)
    checkpoint = tmp_path / "ckpt" / "vivit_tiny"
    save_checkpoint(model, checkpoint_config(model), checkpoint)
    episodes = tmp_path / "episodes"
    episodes.mkdir()
    for seed in range(4):
        write_test_episode(episodes / f"ep{seed}.mcap", frames_per_phase=30, seed=seed, with_depth=False)
    (episodes / "broken.mcap").write_bytes((episodes / "ep0.mcap").read_bytes()[:4000])
    thresholds = np.arange(4.0, 17.0)

    def run(out: Path, executor: ExecutorChoice) -> Any:
        return replay_episodes(
            [episodes], model=str(checkpoint), out_dir=out, thresholds=thresholds, jobs=2, progress=False,
            executor=executor,
        )  # fmt: skip

    local, on_ray = run(tmp_path / "local", ExecutorChoice()), run(tmp_path / "ray", RAY)
    assert [e.probabilities for e in local.episodes] == [e.probabilities for e in on_ray.episodes]
    assert [(f.episode, f.reason) for f in local.failures] == [(f.episode, f.reason) for f in on_ray.failures]
    assert len(on_ray.episodes) == 4 and len(on_ray.failures) == 1
    for local_copy in sorted((tmp_path / "local" / "episodes").glob("*.mcap")):
        assert replayed_content(local_copy) == replayed_content(
            tmp_path / "ray" / "episodes" / local_copy.name
        )
    assert decision_rows(tmp_path / "local", local) == decision_rows(tmp_path / "ray", on_ray)


def replayed_content(path: Path) -> tuple[list[tuple[str, int, bytes]], list[bytes]]:
    """Every message of a replayed copy as (topic, log time, bytes), the decisions without their
    latency (a wall-clock measurement, different in every run wherever it runs)."""
    from mcap.reader import make_reader

    with path.open("rb") as stream:
        reader = make_reader(stream)
        messages = [
            (channel.topic, message.log_time, message.data)
            for _, channel, message in reader.iter_messages()
            if channel.topic != contract.REPLAY_DECISION
        ]
    decisions = []
    for decision in Episode.open(path).decisions():
        decision.ClearField("latency_ms")
        decisions.append(decision.SerializeToString())
    return messages, decisions


def decision_rows(out: Path, result: Any) -> list[dict[str, str]]:
    """decisions.csv of a replay result, without the latency column and with the output
    folder's own path taken out."""
    import csv

    from vtlog.replay.report import write_report

    write_report(result, out)
    with (out / "decisions.csv").open(newline="") as rows:
        return [
            {key: value.replace(str(out), "OUT") for key, value in row.items() if key != "latency_ms"}
            for row in csv.DictReader(rows)
        ]


def test_a_worker_killed_during_a_task_or_an_actor_call_is_retried(tmp_path: Path) -> None:
    assert RETRIES >= 1
    results = list(ray_map(die_on_first_attempt, [(str(tmp_path / "task-2"), 2)]))
    assert [value for value, _ in results] == [4]
    assert (tmp_path / "task-2").read_text() == "xx"  # killed once, run again
    results = list(ray_actor_map(Squarer, (str(tmp_path / "actor"),), "square", [5], actors=1))
    assert [value for value, _ in results] == [25] and (tmp_path / "actor-5").read_text() == "xx"


def test_a_job_that_raises_gives_back_its_own_exception() -> None:
    with pytest.raises(ValueError, match="this job's own problem"):
        list(ray_map(raise_value_error, [("this job's own problem",)]))


def ray_worker_running(function_name: str) -> int | None:
    """The pid of a Ray worker process running `function_name` now (Ray titles a busy worker's
    process ray::<function>), or None."""
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            command = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if command.startswith(f"ray::{function_name}"):
            return int(entry.name)
    return None


def test_a_worker_killed_mid_conversion_is_retried_and_the_output_is_whole(tmp_path: Path) -> None:
    """A real kill: SIGKILL to the Ray worker converting an episode, while it converts. The run
    still converts everything, byte for byte as locally, and leaves no staged debris."""
    import os
    import signal
    import threading
    import time

    source = make_fruit_dataset(tmp_path / "fruit", {"apple": 3, "plum": 3})
    local = convert_sources([source], tmp_path / "local", jobs=1, progress=False)
    outcome: dict[str, Any] = {}
    runner = threading.Thread(
        target=lambda: outcome.update(
            result=convert_sources([source], tmp_path / "ray", progress=False, executor=RAY)
        )
    )
    runner.start()
    killed = None
    deadline = time.monotonic() + 60
    while killed is None and runner.is_alive() and time.monotonic() < deadline:
        killed = ray_worker_running("_convert_one")
        if killed is None:
            time.sleep(0.005)
    assert killed is not None, "no Ray worker was seen converting"
    os.kill(killed, signal.SIGKILL)
    runner.join(120)
    on_ray = outcome["result"]
    assert on_ray.ok and len(on_ray.converted) == len(local.converted) == 6
    assert tree_digest(tmp_path / "local") == tree_digest(tmp_path / "ray")
    assert not [p for p in (tmp_path / "ray").rglob("*") if p.name.startswith(".") and p.is_dir()]


def test_synth_on_ray_writes_the_same_bytes_as_locally(tmp_path: Path) -> None:
    from vtlog.sim import synthesize

    for kind in ("fruit", "rosbag"):
        synthesize(kind, tmp_path / f"local-{kind}", episodes=4, seed=3, jobs=1, progress=False)
        synthesize(kind, tmp_path / f"ray-{kind}", episodes=4, seed=3, progress=False, executor=RAY)
        assert tree_digest(tmp_path / f"local-{kind}") == tree_digest(tmp_path / f"ray-{kind}")
    result = CliRunner().invoke(
        cli, ["synth", "--kind", "fruit", "--episodes", "4", "--seed", "3", "-o", str(tmp_path / "cli"),
              "--executor", "ray"],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert tree_digest(tmp_path / "local-fruit") == tree_digest(tmp_path / "cli")


def tiny_checkpoint(folder: Path, family: str = "vivit") -> Path:
    torch.manual_seed(0)
    model = build_grasp_model(family, "tiny", "visual_tactile", object_classes=OBJECTS)
    checkpoint = folder / f"{family}_tiny"
    save_checkpoint(model, checkpoint_config(model), checkpoint)
    return checkpoint


def test_noise_and_attention_on_ray_give_the_local_numbers_and_files(tmp_path: Path) -> None:
    from tests.episode_factory import write_test_episode
    from vtlog.analysis.attention import run_attention_analysis
    from vtlog.analysis.noise import run_noise_analysis

    checkpoint = tiny_checkpoint(tmp_path / "ckpt")
    episodes = tmp_path / "episodes"
    episodes.mkdir()
    for seed in range(3):
        write_test_episode(episodes / f"ep{seed}.mcap", frames_per_phase=30, seed=seed, with_depth=False)
    noise = {
        name: run_noise_analysis(
            [episodes],
            checkpoint=checkpoint,
            out_dir=tmp_path / f"noise-{name}",
            modalities=("tactile", "visual"),
            sigmas=(20.0, 50.0),
            thresholds=np.arange(4.0, 8.0),
            repeats=2,
            seed=1,
            progress=False,
            executor=executor,
        )
        for name, executor in (("local", ExecutorChoice()), ("ray", RAY))
    }
    assert noise["local"].rows == noise["ray"].rows and len(noise["ray"].episodes) == 3
    assert (tmp_path / "noise-local" / "noise.csv").read_bytes() == (
        tmp_path / "noise-ray" / "noise.csv"
    ).read_bytes()
    attention = {
        name: run_attention_analysis(
            [episodes],
            checkpoint=checkpoint,
            out_dir=tmp_path / f"attention-{name}",
            progress=False,
            executor=executor,
        )
        for name, executor in (("local", ExecutorChoice()), ("ray", RAY))
    }
    assert [e.episode_id for e in attention["ray"].episodes] == [
        e.episode_id for e in attention["local"].episodes
    ]
    assert tree_digest(tmp_path / "attention-local") == tree_digest(tmp_path / "attention-ray")
    result = CliRunner().invoke(
        cli, ["noise", str(episodes), "--checkpoint", str(checkpoint), "--sigma", "20", "--repeats", "2",
              "--thresholds", "4:7:1", "-o", str(tmp_path / "noise-cli"), "--executor", "ray"],
    )  # fmt: skip
    assert result.exit_code == 0, result.output


@pytest.fixture(scope="module")
def grasp_episodes(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """15 simulated grasps of 3 fruits, converted: enough for 5 random splits."""
    from vtlog.sim import synthesize

    root = tmp_path_factory.mktemp("grasps")
    synthesize(
        "fruit", root / "src", episodes=15, classes=("apple", "plum", "lemon"), seed=4, progress=False, jobs=2
    )
    assert convert_sources([root / "src"], root / "episodes", progress=False, jobs=2).ok
    return root / "episodes"


def train_config(data: Path, run: Path, **options: Any) -> Any:
    from vtlog.training.train import TrainConfig

    settings: dict[str, Any] = {
        "task": "grasp", "family": "vivit", "data_dir": data, "run_dir": run, "preset": "tiny", "epochs": 1,
        "batch_size": 4, "seed": 0, "threads": 1, "progress": False, "cache_dir": run.parent / "cache",
        "register": False,
    }  # fmt: skip
    return TrainConfig(**{**settings, **options})


def weights(folder: Path) -> dict[str, bytes]:
    from safetensors.torch import load_file

    return {
        name: tensor.numpy().tobytes() for name, tensor in load_file(folder / "model.safetensors").items()
    }


def test_a_five_split_sweep_on_ray_tasks_writes_the_local_summary(
    grasp_episodes: Path, tmp_path: Path
) -> None:
    from vtlog.training.train import train

    local = train(train_config(grasp_episodes, tmp_path / "local", split="random:5"), echo=lambda _: None)
    on_ray = train(
        train_config(grasp_episodes, tmp_path / "ray", split="random:5", executor=RAY), echo=lambda _: None
    )
    assert len(on_ray.splits) == 5 and on_ray.test_accuracies == local.test_accuracies
    summary = (tmp_path / "ray" / "summary.json").read_bytes()
    assert summary == (tmp_path / "local" / "summary.json").read_bytes()
    for index in range(5):
        split = f"split_{index}"
        assert weights(tmp_path / "ray" / split / "best") == weights(tmp_path / "local" / split / "best")
        assert (tmp_path / "ray" / split / "metrics.csv").is_file()


def test_data_parallel_training_on_two_ray_train_workers_is_reproducible(
    grasp_episodes: Path, tmp_path: Path
) -> None:
    from vtlog.models.checkpoint import read_checkpoint_config
    from vtlog.training.train import train

    runs = [
        train(train_config(grasp_episodes, tmp_path / name, epochs=2, executor=RAY, ray_workers=2), echo=lambda _: None)
        for name in ("first", "second")
    ]  # fmt: skip
    assert weights(tmp_path / "first" / "best") == weights(tmp_path / "second" / "best")
    assert weights(tmp_path / "first" / "last") == weights(tmp_path / "second" / "last")
    first = runs[0].splits[0]
    assert len(first.history) == 2 and first.test is not None and first.best_epoch in (1, 2)
    training = read_checkpoint_config(tmp_path / "first" / "best").training
    assert training["epoch"] == first.best_epoch and training["data_parallel_workers"] == 2
    for name in ("metrics.csv", "test.json"):
        assert (tmp_path / "first" / name).read_bytes().count(b"\n") >= 1
    assert not [
        p for p in (tmp_path / "first").iterdir() if p.name.startswith(".")
    ]  # Ray Train's records gone
    train(train_config(grasp_episodes, tmp_path / "local", epochs=2), echo=lambda _: None)
    assert weights(tmp_path / "local" / "best") != weights(
        tmp_path / "first" / "best"
    )  # other batches, other weights


def test_ray_map_runs_at_most_max_in_flight_jobs_at_once_and_keeps_their_order(tmp_path: Path) -> None:
    # time.monotonic is one clock for every process of this machine, so the spans compare.
    results = list(ray_map(record_span, [(str(tmp_path), i, 0.2) for i in range(4)], max_in_flight=1))
    assert results == [0, 1, 2, 3]
    spans = sorted(tuple(map(float, (tmp_path / str(i)).read_text().split())) for i in range(4))
    assert all(end <= next_start for (_, end), (next_start, _) in pairwise(spans))
