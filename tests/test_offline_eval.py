"""Offline evaluation: the paper's noise, its MSE, the modality ablation, and the two commands."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mimictouch_drake.data.dataset import Trajectory, write_dataset
from mimictouch_drake.eval.offline import ABLATION_WEIGHTS, OfflineNoise, add_noise, offline_mse
from mimictouch_drake.learning.action_mse import normalized_action_mse
from mimictouch_drake.policies.knn.library import DemoLibrary


def test_paper_mse_by_hand():
    low, high = np.array([0, 0, 0, -1, -1, -1.0]), np.array([2, 2, 2, 1, 1, 1.0])
    truth = np.zeros((2, 6))
    predicted = np.array([[1, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 1.0]])
    # Normalized errors 1/2 (translation span 2) and 1/2 (rotation span 2): (0.25 + 0.25) / 2 steps.
    assert normalized_action_mse(predicted, truth, low, high) == pytest.approx(0.25)
    with pytest.raises(ValueError, match="shape"):
        normalized_action_mse(predicted[:1], truth, low, high)


def test_noise_has_the_papers_scales():
    rng = np.random.default_rng(0)
    T = 400
    images = np.full((T, 8, 8, 3), 128, np.uint8)
    audio = np.zeros((T, 64), np.float32)
    X = np.tile(np.eye(4), (T, 1, 1))
    X[:, :3, :3] = np.diag([1.0, -1.0, -1.0])
    noisy_images, noisy_audio, noisy_X = add_noise(
        images, audio, X, rng, OfflineNoise(tactile_sigma=10.0, audio_sigma=0.05))
    assert noisy_images.dtype == np.uint8
    assert np.std(noisy_images.astype(float)) == pytest.approx(10.0, rel=0.05)
    # sigma 0.05 on audio scaled to [0, 1] is 0.1 on the [-1, 1] signal.
    assert np.std(noisy_audio) == pytest.approx(0.1, rel=0.05)
    offset = noisy_X[:, :3, 3]
    assert np.all(np.abs(offset) <= 0.03) and np.abs(offset).max() > 0.029
    assert np.std(offset) == pytest.approx(0.03 / np.sqrt(3), rel=0.1)  # uniform on [-3, 3] cm
    np.testing.assert_array_equal(noisy_X[:, :3, :3], X[:, :3, :3])
    # The paper's sigma 100 on pixels: clipped to 0-255.
    loud, _, _ = add_noise(images, audio, X, rng)
    assert loud.min() == 0 and loud.max() == 255


def _trajectory(rng, T, seed, size=(24, 32), outcome="success", rate_hz=15.0):
    p = [0.5, 0.0, 0.3] + np.cumsum(rng.normal(0, 0.003, (T, 3)), axis=0)
    X = np.tile(np.eye(4), (T, 1, 1))
    X[:, :3, :3] = np.diag([1.0, -1.0, -1.0])
    X[:, :3, 3] = p
    action = np.zeros((T, 6))
    action[:-1, :3] = np.diff(p, axis=0)
    return Trajectory(time=np.arange(T) / rate_hz, X_WE=X,
                      tactile=rng.integers(0, 256, (T, *size, 3), dtype=np.uint8),
                      audio=rng.normal(0, 0.1, (T, 22050)).astype(np.float32), action=action,
                      serial=np.arange(T), phase=np.zeros(T, np.int8), source="human",
                      outcome=outcome, scenario="Default", seed=seed, rate_hz=rate_hz)


@pytest.fixture(scope="module")
def encoders():
    from mimictouch_drake.learning.encoders import Encoders

    return Encoders.random(profile="cpu", seed=0)


@pytest.fixture(scope="module")
def demos():
    rng = np.random.default_rng(2)
    return [_trajectory(rng, 5, seed) for seed in range(3)]


@pytest.fixture(scope="module")
def library(demos, encoders):
    return DemoLibrary.build(demos[:2], encoders, k=1)


def test_mse_is_zero_on_the_library_itself_without_noise_and_grows_with_noise(library, demos,
                                                                             encoders):
    quiet = OfflineNoise(position=0.0, tactile_sigma=0.0, audio_sigma=0.0)
    assert offline_mse(library, demos[:2], encoders, noise=quiet) == {"library": 0.0}
    noisy = offline_mse(library, demos[:2], encoders, seed=1)["library"]
    assert noisy > 0.0
    assert offline_mse(library, demos[:2], encoders, seed=1)["library"] == noisy  # seeded


def test_ablation_pose_only_ignores_tactile_and_audio_noise(library, demos, encoders):
    test = demos[2:]
    a = offline_mse(library, test, encoders, weights=ABLATION_WEIGHTS, seed=3)
    b = offline_mse(library, test, encoders, weights=ABLATION_WEIGHTS, seed=3,
                    noise=OfflineNoise(tactile_sigma=5.0, audio_sigma=0.01))
    assert set(a) == {"none", "T", "A", "T+A"}
    assert a["none"] == b["none"]  # the same pose noise, and pose is all it looks at
    assert a["T"] != b["T"] and a["A"] != b["A"]


def test_other_encoders_are_refused(library, demos):
    from mimictouch_drake.learning.encoders import Encoders

    with pytest.raises(ValueError, match="random-cpu-0.*random-cpu-5"):
        offline_mse(library, demos, Encoders.random(profile="cpu", seed=5))


@pytest.mark.slow
def test_build_library_and_offline_eval_commands(demos, tmp_path, capsys):
    from mimictouch_drake.cli import main

    rng = np.random.default_rng(9)
    write_dataset(tmp_path / "demos.h5", demos[:2] + [_trajectory(rng, 4, 7, outcome="failure")])
    write_dataset(tmp_path / "test.h5", demos[2:])
    out = tmp_path / "lib.npz"
    assert main(["build-library", "--dataset", str(tmp_path / "demos.h5"), "--encoders",
                 "random-cpu-0", "--out", str(out), "--k", "1,2", "--json"]) == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert (report["keys"], report["trajectories"]) == (10, 2)  # the failure is left out
    assert report["k"] in (1, 2) and set(report["validation_mse"]) == {"1", "2"}
    assert report["rate_hz"] == 15.0
    assert DemoLibrary.load(out).encoders_identity == "random-cpu-0"
    # A 5 Hz (teleoperation) dataset is refused for the 15 Hz policy, and nothing is written.
    write_dataset(tmp_path / "slow.h5", [_trajectory(rng, 4, 8, rate_hz=5.0)])
    assert main(["build-library", "--dataset", str(tmp_path / "slow.h5"), "--encoders",
                 "random-cpu-0", "--out", str(tmp_path / "slow.npz")]) == 1
    assert "5 Hz, the library is for a 15 Hz policy" in capsys.readouterr().err
    assert not (tmp_path / "slow.npz").exists()

    assert main(["offline-eval", "--library", str(out), "--test", str(tmp_path / "test.h5"),
                 "--ablation", "--json"]) == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert report["mse"] > 0 and report["actions"] == 4
    assert set(report["ablation"]) == {"none", "T", "A", "T+A"}
    assert report["ablation"]["T+A"] == pytest.approx(report["mse"])  # the library's own 1,1,1

    assert main(["offline-eval", "--library", str(out), "--test", str(tmp_path / "test.h5"),
                 "--encoders", "random-cpu-1"]) == 1
    assert "random-cpu-0" in capsys.readouterr().err
