"""Tests for mimictouch_drake.learning.training and the train-encoders command (tiny networks)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from mimictouch_drake.data.dataset import Trajectory, write_dataset
from mimictouch_drake.learning.byol import BYOLConfig
from mimictouch_drake.learning.byol_a import BYOLAConfig
from mimictouch_drake.learning.encoders import PROFILES, EncoderProfile, Encoders
from mimictouch_drake.learning.training import CheckpointError, train_encoders

torch.set_num_threads(2)

TINY = EncoderProfile(
    name="tiny",
    tactile=BYOLConfig(image_size=32, projector_hidden_dim=64, predictor_hidden_dim=64,
                       projector_output_dim=32),
    audio=BYOLAConfig(feature_dim=64, conv_channels=8, projector_hidden_dim=64, predictor_hidden_dim=64,
                      projector_output_dim=32, mixup_memory=32),
    epochs=2, batch_size=8, samples_per_epoch=0)


def make_trajectories(n=3, T=12, seed=0, window=22050):
    """Stationary trajectories with a moving bright blob on the gel and noise bursts in the audio."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:24, 0:32]
    out = []
    for i in range(n):
        images = np.empty((T, 24, 32, 3), np.uint8)
        for k in range(T):
            blob = np.exp(-((xx - 4 - 2 * k) ** 2 + (yy - 12) ** 2) / 18.0)
            images[k] = np.clip(80 + 150 * blob[..., None] + rng.normal(0, 3, (24, 32, 3)), 0, 255)
        audio = (rng.standard_normal((T, window)) * np.linspace(0.01, 0.3, T)[:, None]).astype(np.float32)
        out.append(Trajectory(
            time=np.arange(T) / 15.0, X_WE=np.tile(np.eye(4), (T, 1, 1)), tactile=images, audio=audio,
            action=np.zeros((T, 6)), serial=np.arange(T), phase=np.minimum(np.arange(T) // 3, 3).astype(np.int8),
            source="human", outcome="success", scenario="test", seed=seed + i))
    return out


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("data") / "tiny.h5", make_trajectories())


@pytest.mark.slow
def test_files_per_epoch_and_resume_continues_from_the_saved_epoch(tmp_path, dataset):
    a, b = tmp_path / "a", tmp_path / "b"
    first = train_encoders(dataset, a, TINY, epochs=1, progress=False)
    assert (first.epochs, first.resumed_from, first.samples) == (1, 0, 36)
    for name in ("checkpoint.pt", "encoders.pt", "config.json", "training_curve.png"):
        assert (a / name).is_file(), name
    assert (a / "training_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    config = json.loads((a / "config.json").read_text())
    assert config["profile"] == "tiny" and config["tactile"]["image_size"] == 32
    assert config["dataset_samples"] == 36 and config["batch_size"] == 8
    after_one = Encoders.load(a)

    resumed = train_encoders(dataset, a, TINY, epochs=2, progress=False)
    assert (resumed.epochs, resumed.resumed_from, len(resumed.history)) == (2, 1, 2)
    assert resumed.history[0] == first.history[0]  # the first epoch was not run again
    straight = train_encoders(dataset, b, TINY, epochs=2, progress=False)
    images, windows = make_trajectories(n=1, seed=9)[0].tactile, make_trajectories(n=1, seed=9)[0].audio
    resumed_enc, straight_enc = Encoders.load(a), Encoders.load(b)
    # resuming is exact: the same weights as two epochs without a break
    np.testing.assert_allclose(resumed_enc.embed_tactile(images), straight_enc.embed_tactile(images),
                               rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(resumed_enc.embed_audio(windows), straight_enc.embed_audio(windows),
                               rtol=1e-5, atol=1e-6)
    assert resumed.history == straight.history
    assert resumed_enc.identity != after_one.identity  # epoch 2 rewrote the encoders
    again = train_encoders(dataset, a, TINY, epochs=2, progress=False)
    assert (again.epochs, again.resumed_from) == (2, 2)  # nothing left to do
    assert Encoders.load(a).identity == resumed_enc.identity


def test_mismatching_config_or_corrupt_checkpoint_is_a_clear_error(tmp_path, dataset):
    import dataclasses

    train_encoders(dataset, tmp_path, dataclasses.replace(TINY, samples_per_epoch=16), epochs=1,
                   progress=False)
    with pytest.raises(CheckpointError, match=r"checkpoint.pt: the run in this folder has another "
                                              r"configuration \(samples_per_epoch: saved 16, asked for 0"):
        train_encoders(dataset, tmp_path, TINY, epochs=2, progress=False)
    with pytest.raises(CheckpointError, match=r"seed: saved 0, asked for 1"):
        train_encoders(dataset, tmp_path, dataclasses.replace(TINY, samples_per_epoch=16), epochs=2,
                       seed=1, progress=False)
    path = tmp_path / "checkpoint.pt"
    path.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(CheckpointError, match="checkpoint.pt: not a readable training checkpoint"):
        train_encoders(dataset, tmp_path, TINY, epochs=2, progress=False)


def test_audio_windows_of_another_length_are_named(tmp_path):
    trajectories = make_trajectories(n=1, window=11025)
    with pytest.raises(ValueError, match=r"trajectory 0: audio windows of 11025 samples at 44100 Hz; "
                                         r"the encoders expect 22050"):
        train_encoders(trajectories, tmp_path, TINY, epochs=1, progress=False)


def test_train_encoders_command(tmp_path, dataset, monkeypatch, capsys):
    from mimictouch_drake.cli import main

    monkeypatch.setitem(PROFILES, "cpu", TINY)  # the command's profile, with tiny networks
    rc = main(["train-encoders", "--dataset", str(dataset), "--out", str(tmp_path), "--epochs", "1",
               "--json"])
    assert rc == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert report["epochs"] == 1 and report["out_dir"] == str(tmp_path)
    assert report["samples_per_s"] > 0 and report["wall_time_s"] > 0
    assert 0.0 <= report["final_tactile_loss"] <= 8.0 and 0.0 <= report["final_audio_loss"] <= 8.0
    assert Encoders.load(tmp_path).tactile_dim == 512
    (tmp_path / "checkpoint.pt").write_bytes(b"not a checkpoint")
    assert main(["train-encoders", "--dataset", str(dataset), "--out", str(tmp_path)]) == 1
    assert "not a readable training checkpoint" in capsys.readouterr().err


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_training_on_cuda(tmp_path, dataset):
    report = train_encoders(dataset, tmp_path, TINY, epochs=1, device="cuda", progress=False)
    assert report.epochs == 1 and np.isfinite(report.tactile_loss) and np.isfinite(report.audio_loss)
    assert Encoders.load(tmp_path).embed_tactile(make_trajectories(n=1)[0].tactile).shape == (12, 512)
