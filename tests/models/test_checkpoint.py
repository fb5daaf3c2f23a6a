"""Checkpoint round trip (safetensors + JSON) and the errors a user gets for a bad checkpoint."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import pytest
import torch

from vtlog import __version__
from vtlog.models import (
    FRUIT_CLASS_NAMES,
    TACTILE_GRASP_GEOMETRY,
    VISUAL_GEOMETRY,
    build_grasp_model,
    build_slip_model,
    checkpoint_config,
    load_checkpoint,
    load_weights,
    save_checkpoint,
)
from vtlog.models.errors import CheckpointError

FrameMaker = Callable[..., torch.Tensor]


@pytest.mark.parametrize("family", ["timesformer", "vivit", "cnn_lstm"])
def test_round_trip_gives_identical_outputs(tmp_path: Path, family: str, make_frames: FrameMaker) -> None:
    model = build_grasp_model(family, "tiny", object_classes=FRUIT_CLASS_NAMES).eval()  # type: ignore[arg-type]
    config = checkpoint_config(model, training={"epochs": 3, "note": "unit test"})
    save_checkpoint(model, config, tmp_path / "ckpt")
    loaded, loaded_config = load_checkpoint(tmp_path / "ckpt")
    assert isinstance(loaded, type(model))
    pv, pt = make_frames(2, 8, VISUAL_GEOMETRY, 1), make_frames(2, 8, TACTILE_GRASP_GEOMETRY, 2)
    with torch.inference_mode():
        fused, fused_loaded = model.embed(pv, pt, pv, pt), loaded.embed(pv, pt, pv, pt)
        assert torch.equal(fused, fused_loaded)
        thresholds = torch.arange(4.0, 17.0)
        assert torch.equal(
            model.score_thresholds(fused, thresholds), loaded.score_thresholds(fused, thresholds)
        )
        assert torch.equal(model.classify_object(fused), loaded.classify_object(fused))
    assert loaded_config == config
    # No temporary files are left behind by the atomic writes.
    assert sorted(p.name for p in (tmp_path / "ckpt").iterdir()) == ["config.json", "model.safetensors"]


def test_config_json_has_the_documented_keys(tmp_path: Path) -> None:
    model = build_grasp_model("vivit", "tiny", object_classes=FRUIT_CLASS_NAMES)
    _, config_path = save_checkpoint(model, None, tmp_path / "m.safetensors")
    assert config_path == tmp_path / "m.json"
    data = json.loads(config_path.read_text())
    assert data["model"]["family"] == "vivit"
    assert data["model"]["preset"] == "tiny"
    assert data["model"]["task"] == "grasp"
    assert data["model"]["modality"] == "visual_tactile"
    assert data["input_sizes"] == {"visual": [160, 120], "tactile": [200, 150]}
    assert data["frames_per_sequence"] == 8
    assert data["frame_indices"] == {
        "pinch": [0, 3, 6, 9, 12, 15, 18, 21],
        "slide": [8, 11, 14, 17, 20, 23, 26, 29],
    }
    assert data["class_names"] == ["slip", "safe", "damage"]
    assert data["object_class_names"] == list(FRUIT_CLASS_NAMES)
    assert data["vtlog_version"] == __version__


def test_slip_round_trip(tmp_path: Path, make_frames: FrameMaker) -> None:
    model = build_slip_model("timesformer", "tiny", "tactile").eval()
    save_checkpoint(model, None, tmp_path)
    loaded, config = load_checkpoint(tmp_path, task="slip")
    assert config.frame_indices == {"slip_from_key_frame": list(range(14))}
    assert config.object_class_names is None
    frames = make_frames(1, 14, VISUAL_GEOMETRY)
    with torch.inference_mode():
        assert torch.equal(model(None, frames), loaded(None, frames))


def test_wrong_family_names_both(tmp_path: Path) -> None:
    save_checkpoint(build_grasp_model("vivit", "tiny"), None, tmp_path)
    with pytest.raises(
        CheckpointError, match=r"family is 'vivit' in the checkpoint but 'timesformer' is expected"
    ):
        load_checkpoint(tmp_path, family="timesformer")
    with pytest.raises(
        CheckpointError, match=r"family is 'vivit' in the checkpoint but 'timesformer' is expected"
    ):
        load_weights(build_grasp_model("timesformer", "tiny"), tmp_path)


def test_wrong_input_size_names_both(tmp_path: Path) -> None:
    save_checkpoint(build_grasp_model("vivit", "tiny"), None, tmp_path)
    with pytest.raises(
        CheckpointError, match=r"tactile input size is 200x150 \(W x H\) in the checkpoint but 160x120"
    ):
        load_checkpoint(tmp_path, input_sizes={"tactile": (160, 120)})
    from vtlog.models import InputGeometry

    other = build_grasp_model("vivit", "tiny", tactile=InputGeometry((160, 120), (16, 12)))
    with pytest.raises(CheckpointError, match=r"200x150 \(W x H\) in the checkpoint but 160x120 is expected"):
        load_weights(other, tmp_path)


def test_damaged_weights_name_the_file(tmp_path: Path) -> None:
    weights, _ = save_checkpoint(build_grasp_model("vivit", "tiny"), None, tmp_path)
    weights.write_bytes(weights.read_bytes()[: weights.stat().st_size // 2])
    with pytest.raises(CheckpointError, match="damaged") as info:
        load_checkpoint(tmp_path)
    assert str(weights) in str(info.value)


def test_missing_and_damaged_config_name_the_file(tmp_path: Path) -> None:
    _, config_path = save_checkpoint(build_grasp_model("vivit", "tiny"), None, tmp_path)
    config_path.write_text('{"format": "vtlog-checkpoint",\n  "model": ')
    with pytest.raises(CheckpointError, match="not valid JSON") as info:
        load_checkpoint(tmp_path)
    assert f"{config_path}:2" in str(info.value)
    config_path.unlink()
    with pytest.raises(CheckpointError, match="missing") as info:
        load_checkpoint(tmp_path)
    assert str(config_path) in str(info.value)


def test_weights_of_another_model_are_refused(tmp_path: Path) -> None:
    save_checkpoint(build_grasp_model("vivit", "tiny"), None, tmp_path / "a")
    save_checkpoint(build_grasp_model("timesformer", "tiny"), None, tmp_path / "b")
    (tmp_path / "a" / "model.safetensors").replace(tmp_path / "b" / "model.safetensors")
    with pytest.raises(CheckpointError, match=r"saved for another model than config\.json describes"):
        load_checkpoint(tmp_path / "b")


def test_version_1_checkpoint_keeps_its_uncentred_function(tmp_path: Path, make_frames: FrameMaker) -> None:
    # A version 1 model fed uncentred pixels: its weights alone, no pixel_mean buffers.
    from safetensors.torch import load_file, save_file

    model = build_grasp_model("timesformer", "tiny").eval()
    for encoder in (model.visual_encoder, model.tactile_encoder):
        encoder.patch_embed.set_pixel_mean(torch.zeros(3))  # type: ignore[union-attr]
    weights, config_path = save_checkpoint(model, None, tmp_path / "old")
    tensors = {k: v for k, v in load_file(str(weights)).items() if not k.endswith("pixel_mean")}
    save_file(tensors, str(weights))
    data = json.loads(config_path.read_text())
    data["format_version"] = 1
    config_path.write_text(json.dumps(data))

    loaded, config = load_checkpoint(tmp_path / "old")
    assert config.format_version == 1
    pv, pt = make_frames(2, 8, VISUAL_GEOMETRY, 1), make_frames(2, 8, TACTILE_GRASP_GEOMETRY, 2)
    with torch.inference_mode():
        assert torch.equal(model.embed(pv, pt, pv, pt), loaded.embed(pv, pt, pv, pt))
    # Saved again, it is a current-version checkpoint with its (zero) centres.
    save_checkpoint(loaded, None, tmp_path / "new")
    assert json.loads((tmp_path / "new" / "config.json").read_text())["format_version"] == 2
    assert any(k.endswith("pixel_mean") for k in load_file(str(tmp_path / "new" / "model.safetensors")))


def test_checkpoint_from_a_newer_vtlog_is_refused(tmp_path: Path) -> None:
    _, config_path = save_checkpoint(build_grasp_model("vivit", "tiny"), None, tmp_path / "ckpt")
    data = json.loads(config_path.read_text())
    data["format_version"] = 99
    config_path.write_text(json.dumps(data))
    with pytest.raises(CheckpointError, match="newer than this vtlog reads"):
        load_checkpoint(tmp_path / "ckpt")


def test_saving_the_same_model_twice_gives_the_same_bytes(tmp_path: Path) -> None:
    model = build_grasp_model("vivit", "tiny")
    digests = set()
    for index in range(4):
        weights, config = save_checkpoint(model, None, tmp_path / f"copy{index}")
        digests.add((weights.read_bytes(), config.read_bytes()))
    assert len(digests) == 1


def test_a_checkpoint_is_found_from_its_run_folder_its_weights_file_or_its_config(tmp_path: Path) -> None:
    """`--checkpoint RUN/best/model.safetensors` (and RUN, RUN/last, config.json) finds the
    checkpoint: the config sits beside the weights as config.json, not as model.json."""
    from vtlog.models.checkpoint import readable_checkpoint

    model = build_grasp_model("vivit", "tiny")
    for part in ("best", "last"):
        save_checkpoint(model, None, tmp_path / "run" / part)
    for given, found in (
        (tmp_path / "run", tmp_path / "run" / "best"),
        (tmp_path / "run" / "last", tmp_path / "run" / "last"),
        (tmp_path / "run" / "best" / "model.safetensors", tmp_path / "run" / "best"),
        (tmp_path / "run" / "last" / "config.json", tmp_path / "run" / "last"),
    ):
        assert readable_checkpoint(given) == found
        _, config = load_checkpoint(given)
        assert config.spec == model.spec
    from vtlog.models import read_checkpoint_config

    assert read_checkpoint_config(tmp_path / "run" / "best" / "model.safetensors").spec == model.spec
