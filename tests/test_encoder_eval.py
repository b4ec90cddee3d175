"""Phase retrieval as the measure of the embeddings (eval/encoder_eval.py, `eval-encoders`)."""

from __future__ import annotations

import json

import cv2
import librosa
import numpy as np
import pytest

from mimictouch_drake.data.dataset import Trajectory, write_dataset
from mimictouch_drake.eval.encoder_eval import (FEATURES, RAW_TACTILE_SIZE, EncoderEvalError,
                                                evaluate_features, knn_predict, labelled_indices,
                                                plot_embeddings, raw_audio_features,
                                                raw_tactile_features, split_by_trajectory)
from mimictouch_drake.learning.byol_a import BYOLAConfig

AUDIO = BYOLAConfig()  # what the audio encoder takes: 0.5 s windows at 44.1 kHz
RATE, AUDIO_WINDOW_SAMPLES = AUDIO.input_rate, AUDIO.window_samples


def _trajectory(phases, seed: int, size=(24, 32)) -> Trajectory:
    """A still trajectory whose touch and sound tell the phase: a bright square whose place
    depends on the phase, and a tone whose pitch does, both under noise."""
    rng = np.random.default_rng(seed)
    phases = np.asarray(phases, np.int8)
    T = len(phases)
    h, w = size
    tactile = rng.integers(0, 40, (T, h, w, 3), dtype=np.uint8)
    t = np.arange(AUDIO_WINDOW_SAMPLES) / RATE
    audio = 0.01 * rng.normal(size=(T, AUDIO_WINDOW_SAMPLES))
    for k, p in enumerate(phases):
        if p >= 0:
            tactile[k, 2:10, 2 + 7 * p:9 + 7 * p] = 230
            audio[k] += 0.2 * np.sin(2 * np.pi * (300.0 * 2 ** p) * t + rng.uniform(0, 6))
    return Trajectory(time=np.arange(T) / 15.0, X_WE=np.tile(np.eye(4), (T, 1, 1)),
                      tactile=tactile, audio=audio.astype(np.float32), action=np.zeros((T, 6)),
                      serial=np.arange(T, dtype=np.int64), phase=phases, source="human",
                      outcome="success", scenario="Default", seed=seed)


def _demo_phases(rng) -> np.ndarray:
    """A demonstration's phase sequence: no contact, touching, sliding, inserted, one or two
    samples each, after an unknown sample."""
    return np.concatenate([[-1]] + [np.full(rng.integers(1, 3), p) for p in range(4)])


def test_retrieval_is_perfect_where_the_embedding_identifies_the_phase_and_chance_when_shuffled():
    rng = np.random.default_rng(0)
    N = 3000
    phase = rng.choice(4, N, p=[0.4, 0.1, 0.2, 0.3])
    trajectory = rng.integers(0, 30, N)
    identifying = np.eye(4)[phase] + 0.1 * rng.normal(size=(N, 4))
    ev = evaluate_features({"id": identifying, "noise": rng.normal(size=(N, 8))}, phase,
                           trajectory, seed=3)
    assert ev.report["id_accuracy"] == 1.0
    assert ev.report["details"]["id"]["balanced_accuracy"] == 1.0
    train, held = ev.held_out == 0, ev.held_out
    p_train = np.bincount(phase[train], minlength=4) / train.sum()
    p_held = np.bincount(phase[held], minlength=4) / held.sum()
    chance = float(p_train @ p_held)  # a random training label matches this often
    assert abs(ev.report["noise_accuracy"] - chance) < 0.04
    # The same identifying features, but the labels shuffled: no better than chance either.
    shuffled = rng.permutation(phase)
    ev2 = evaluate_features({"id": identifying}, shuffled, trajectory, seed=3, k=5)
    assert abs(ev2.report["id_accuracy"] - chance) < 0.04
    # The majority baseline: always answering the training set's most common phase (0).
    assert ev.report["majority_phase"] == "no contact"
    assert ev.report["majority_accuracy"] == pytest.approx(np.mean(phase[held] == 0))
    assert ev.report["held_out_phase_counts"]["sliding"] == int(np.sum(phase[held] == 2))
    assert sum(ev.report["train_phase_counts"].values()) == ev.report["train_samples"]


def test_knn_votes_and_breaks_ties_by_the_nearest():
    train = np.array([[0.0], [1.0], [1.1], [5.0]])
    labels = np.array([2, 1, 1, 3])
    query = np.array([[0.1], [0.9], [4.0]])
    assert knn_predict(train, labels, query, k=1).tolist() == [2, 1, 3]
    # k = 3: the two 1s outvote the nearer 2.
    assert knn_predict(train, labels, query, k=3).tolist() == [1, 1, 1]
    # k = 2 at 0.1: one 2 (nearest) and one 1 tie; the nearest wins.
    assert knn_predict(train, labels, query[:1], k=2).tolist() == [2]
    with pytest.raises(EncoderEvalError, match="k: expected 1 .. 4"):
        knn_predict(train, labels, query, k=5)
    with pytest.raises(EncoderEvalError, match=r"\(N, D\)"):
        knn_predict(train, labels, np.zeros((2, 3)))


@pytest.mark.parametrize("share", [0.1, 0.3, 0.5, 0.9])
def test_split_holds_out_whole_trajectories(share):
    rng = np.random.default_rng(1)
    trajectory = rng.integers(0, 12, 500)
    splits = set()
    for seed in range(6):
        train, held = split_by_trajectory(trajectory, held_out_share=share, seed=seed)
        assert not np.any(train & held) and np.all(train | held)
        assert not set(trajectory[train]) & set(trajectory[held])
        assert len(set(trajectory[held])) == int(np.clip(round(share * 12), 1, 11))
        again = split_by_trajectory(trajectory, held_out_share=share, seed=seed)[1]
        assert np.array_equal(held, again)
        splits.add(tuple(sorted(set(trajectory[held]))))
    assert len(splits) > 1  # the seed chooses the split


def test_split_needs_two_trajectories_and_a_share():
    with pytest.raises(EncoderEvalError, match="at least 2 trajectories"):
        split_by_trajectory(np.zeros(10, np.int64))
    with pytest.raises(EncoderEvalError, match="held_out_share"):
        split_by_trajectory(np.arange(10), held_out_share=1.0)


def test_unlabelled_or_wrong_audio_is_refused():
    rng = np.random.default_rng(2)
    unknown = [_trajectory(np.full(4, -1), seed) for seed in range(2)]
    with pytest.raises(EncoderEvalError, match="demos.h5: no labelled samples"):
        labelled_indices(unknown, "demos.h5")
    good = _trajectory(_demo_phases(rng), 0)
    assert labelled_indices([good] + unknown)[0].tolist() == list(range(1, len(good)))
    short = _trajectory([0, 1], 1)
    short.audio = short.audio[:, :11025].copy()
    with pytest.raises(EncoderEvalError, match="trajectory 1: audio: .*22050 samples at 44100 "
                                               "Hz, got 11025"):
        labelled_indices([good, short])


def test_raw_tactile_features_are_the_downscaled_image():
    image = np.zeros((240, 320, 3), np.uint8)
    image[:120] = 255  # top half white
    x = raw_tactile_features(image[None])
    w, h = RAW_TACTILE_SIZE
    assert x.shape == (1, w * h * 3)
    grid = x.reshape(h, w, 3)
    assert np.all(grid[: h // 2] == 1.0) and np.all(grid[h // 2:] == 0.0)


def test_raw_audio_features_are_a_log_mel_spectrogram_with_the_tone_in_its_band():
    t = np.arange(AUDIO_WINDOW_SAMPLES) / RATE
    tones = np.stack([np.sin(2 * np.pi * f * t) for f in (500.0, 3000.0)]).astype(np.float32)
    x = raw_audio_features(tones)
    frames = 1 + 8000 // 160  # 0.5 s at 16 kHz, 10 ms hop, centred frames
    assert x.shape == (2, 64 * frames)
    centres = librosa.mel_frequencies(64 + 2, fmin=60.0, fmax=7800.0)[1:-1]
    for f, spectrum in zip((500.0, 3000.0), x.reshape(2, 64, frames)):
        loudest = int(np.argmax(spectrum[:, frames // 2]))
        assert abs(centres[loudest] - f) < 0.1 * f


def test_plot_is_a_png_with_a_panel_per_feature(tmp_path):
    rng = np.random.default_rng(4)
    phase = rng.integers(0, 4, 200)
    ev = evaluate_features({name: rng.normal(size=(200, 5)) + phase[:, None] for name in FEATURES},
                           phase, rng.integers(0, 5, 200))
    path = plot_embeddings(ev, tmp_path / "plot.png")
    image = cv2.imread(str(path))
    assert image is not None and image.shape[0] > 400 and image.shape[1] > 1000
    assert not list(tmp_path.glob(".*tmp"))
    with pytest.raises(EncoderEvalError, match="PNG"):
        plot_embeddings(ev, tmp_path / "plot.jpg")


@pytest.fixture(scope="module")
def encoders():
    """Two cpu-profile encoders of different random weights: one as "trained", one as baseline."""
    from mimictouch_drake.learning.encoders import Encoders

    return Encoders.random(profile="cpu", seed=1), Encoders.random(profile="cpu", seed=0)


@pytest.fixture(scope="module")
def demos():
    rng = np.random.default_rng(5)
    return [_trajectory(_demo_phases(rng), seed) for seed in range(4)]


@pytest.mark.slow
def test_evaluate_encoders_compares_trained_random_and_raw_features(encoders, demos):
    from mimictouch_drake.eval.encoder_eval import evaluate_encoders

    from mimictouch_drake.learning.byol_a import SpectrogramStats

    trained, random = encoders
    # As a trained encoder has: its training set's log-mel statistics, not the identity.
    trained = trained.with_audio_stats(SpectrogramStats(mean=-6.0, std=2.5))
    ev = evaluate_encoders(demos, trained, random, held_out_share=0.5, seed=2)
    r = ev.report
    labelled = sum(int(np.sum(t.phase >= 0)) for t in demos)
    assert r["labelled_samples"] == labelled == len(ev.phase)
    assert r["encoders"] == trained.identity and r["random_encoders"] == "random-cpu-0"
    assert len(r["held_out_trajectories"]) == 2
    for name in FEATURES:
        assert 0.0 <= r[f"{name}_accuracy"] <= 1.0
    # The synthetic touch and sound tell the phase: the raw baselines retrieve it exactly, which
    # also shows that every feature row stays with its own sample's label.
    assert r["raw_tactile_accuracy"] == 1.0 and r["raw_audio_accuracy"] == 1.0
    assert r["details"]["tactile"]["dim"] == trained.tactile_dim
    assert r["details"]["raw_audio"]["dim"] == 64 * 51
    first = np.flatnonzero(demos[0].phase >= 0)
    n = len(first)
    np.testing.assert_allclose(ev.features["tactile"][:n], trained.embed_tactile(demos[0].tactile[first]),
                               rtol=1e-5, atol=1e-6)
    # The random baseline differs from the trained encoders by its weights alone: it gets their
    # pre-normalization, which changes its embeddings.
    assert r["audio_statistics"] == [-6.0, 2.5]
    windows = demos[0].audio[first]
    np.testing.assert_allclose(ev.features["random_audio"][:n],
                               random.with_audio_stats(trained.audio_stats).embed_audio(windows),
                               rtol=1e-5, atol=1e-6)
    assert not np.allclose(ev.features["random_audio"][:n], random.embed_audio(windows), atol=1e-3)
    assert random.audio_stats == SpectrogramStats()  # the baseline itself is left as it was
    # Other embeddings, another identity: a library keyed by it cannot pass for random-cpu-0's.
    assert random.with_audio_stats(trained.audio_stats).identity == \
        "random-cpu-0+audio_stats(-6,2.5)" != random.identity
    assert np.array_equal(ev.phase[:n], demos[0].phase[first])


def test_encoders_of_the_wrong_dims_are_refused(encoders, demos, monkeypatch):
    from mimictouch_drake.eval.encoder_eval import evaluate_encoders
    from mimictouch_drake.learning.encoders import Encoders

    trained, random = encoders
    paper = Encoders.random(profile="paper", seed=0)
    with pytest.raises(EncoderEvalError, match="random-paper-0.*tactile 2048.*same profile"):
        evaluate_encoders(demos, trained, paper)
    real = trained.embed_audio
    monkeypatch.setattr(trained, "embed_audio", lambda windows: real(windows)[:, :100])
    with pytest.raises(EncoderEvalError, match=r"random-cpu-1\): audio: expected embeddings of "
                                               r"shape \(\d+, 512\).*got \(\d+, 100\)"):
        evaluate_encoders(demos, trained, random)


@pytest.mark.slow
def test_eval_encoders_command_prints_the_json_keys_and_writes_the_plot(encoders, demos, tmp_path,
                                                                         capsys):
    import hashlib

    from mimictouch_drake.cli import main

    dataset = write_dataset(tmp_path / "demos.h5", demos[:2])
    encoders_file = encoders[0].save(tmp_path / "encoders")
    plot = tmp_path / "embeddings.png"
    rc = main(["eval-encoders", "--dataset", str(dataset), "--encoders", str(tmp_path / "encoders"),
               "--held_out", "0.5", "--plot", str(plot), "--json"])
    assert rc == 0
    out = capsys.readouterr().out.strip().splitlines()
    report = json.loads(out[-1])
    for key in ("tactile_accuracy", "audio_accuracy", "raw_tactile_accuracy", "raw_audio_accuracy",
                "random_tactile_accuracy", "random_audio_accuracy", "majority_accuracy",
                "train_phase_counts", "held_out_phase_counts"):
        assert key in report
    assert report["encoders"] == hashlib.sha256(encoders_file.read_bytes()).hexdigest()
    assert report["random_encoders"] == "random-cpu-0"  # the loaded profile, the default seed
    assert report["raw_tactile_accuracy"] == 1.0
    assert cv2.imread(str(plot)) is not None


def test_eval_encoders_command_names_a_missing_dataset_or_encoders(demos, tmp_path, capsys):
    from mimictouch_drake.cli import main

    missing = tmp_path / "nothing.h5"
    assert main(["eval-encoders", "--dataset", str(missing), "--encoders", str(tmp_path)]) == 1
    assert f"{missing}: no such dataset file" in capsys.readouterr().err
    dataset = write_dataset(tmp_path / "demos.h5", demos[:2])
    assert main(["eval-encoders", "--dataset", str(dataset), "--encoders", str(tmp_path)]) == 1
    assert "no encoders file" in capsys.readouterr().err


def test_principal_components_match_the_exact_ones():
    from mimictouch_drake.eval.encoder_eval import principal_components

    rng = np.random.default_rng(6)
    basis, _ = np.linalg.qr(rng.normal(size=(300, 3)))
    x = (rng.normal(size=(400, 3)) * [10.0, 5.0, 1.0]) @ basis.T + 0.1 * rng.normal(size=(400, 300))
    centred = x - x.mean(axis=0)
    exact = centred @ np.linalg.svd(centred, full_matrices=False)[2][:2].T
    fast = principal_components(x + 7.0)  # the mean is removed
    for i in range(2):
        assert abs(np.corrcoef(fast[:, i], exact[:, i])[0, 1]) > 0.9999
        assert np.var(fast[:, i]) == pytest.approx(np.var(exact[:, i]), rel=1e-6)
