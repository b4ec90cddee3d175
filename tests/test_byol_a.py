"""Tests for mimictouch_drake.learning.byol_a (BYOL-A on audio; torch, librosa, CPU)."""

from __future__ import annotations

import dataclasses

import librosa
import numpy as np
import pytest
import torch

from mimictouch_drake.learning.byol_a import (BYOLA, AudioAugment, AudioNTT2020, BYOLAConfig,
                                              LogMixupExp, RandomResizeCrop, SpectrogramStats,
                                              log_mel_spectrogram)

torch.set_num_threads(2)

SMALL = BYOLAConfig(feature_dim=64, conv_channels=8, projector_hidden_dim=64, predictor_hidden_dim=64,
                    projector_output_dim=32, mixup_memory=16)


def tones(freqs, n=22050, rate=44100.0, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    return np.stack([0.5 * np.sin(2 * np.pi * f * t) + 0.01 * rng.standard_normal(n)
                     for f in freqs]).astype(np.float32)


def test_spectrogram_matches_librosa_with_the_stated_parameters():
    windows = tones([440.0, 2500.0])
    out = log_mel_spectrogram(windows, BYOLAConfig())
    assert out.shape == (2, 64, 51) and out.dtype == np.float32  # 0.5 s -> 51 frames of 10 ms
    for window, ours in zip(windows, out):
        y = librosa.resample(window, orig_sr=44100, target_sr=16000)
        mel = librosa.feature.melspectrogram(y=y, sr=16000, n_fft=1024, hop_length=160, n_mels=64,
                                             fmin=60.0, fmax=7800.0, power=2.0)
        np.testing.assert_allclose(ours, np.log(mel + np.finfo(np.float32).eps), rtol=1e-4, atol=1e-4)
    # each tone's energy sits in the mel band around its frequency
    centres = librosa.mel_frequencies(n_mels=66, fmin=60.0, fmax=7800.0)[1:-1]
    for f, spectrum in zip([440.0, 2500.0], out.mean(axis=2)):
        assert abs(centres[int(np.argmax(spectrum))] - f) < 0.1 * f


def test_stats_prenormalize_to_zero_mean_unit_std():
    x = log_mel_spectrogram(tones([300.0, 900.0, 3000.0]), BYOLAConfig())
    stats = SpectrogramStats.of(x)
    z = stats.apply(x)
    assert abs(z.mean()) < 1e-4 and abs(z.std() - 1.0) < 1e-4
    with pytest.raises(ValueError, match="std > 0"):
        SpectrogramStats(0.0, 0.0)


def test_mixup_ratio_zero_is_the_identity_and_mixing_stays_between_the_clips():
    g = torch.Generator().manual_seed(0)
    x, z = torch.randn(4, 1, 8, 10), torch.randn(4, 1, 8, 10)
    identity = LogMixupExp(ratio=0.0, memory=8, generator=g)
    identity.remember(z)
    torch.testing.assert_close(identity(x), x, rtol=0, atol=1e-6)
    mix = LogMixupExp(ratio=0.4, memory=8, generator=g)
    assert torch.equal(mix(x), x)  # nothing remembered yet: nothing to mix with
    mix.remember(z[:1])
    mixed = mix(x)
    assert not torch.allclose(mixed, x)
    # log((1 - l) e^x + l e^z) lies between x and z, and moves at most log(1 - 0.4) below x
    assert torch.all(mixed >= torch.minimum(x, z[:1]) - 1e-5)
    assert torch.all(mixed <= torch.maximum(x, z[:1]) + 1e-5)
    assert torch.all(mixed >= x + np.log(0.6) - 1e-5)
    mix.remember(torch.randn(20, 1, 8, 10))
    assert len(mix.memory) == 8  # a memory of the last `memory` clips


def test_random_resize_crop_keeps_size_is_seeded_and_unit_scales_are_identity():
    x = torch.randn(3, 1, 64, 51)
    crop = RandomResizeCrop(BYOLAConfig(), torch.Generator().manual_seed(1))
    y = crop(x)
    assert y.shape == x.shape and not torch.allclose(y, x)
    again = RandomResizeCrop(BYOLAConfig(), torch.Generator().manual_seed(1))(x)
    assert torch.equal(y, again)
    unit = dataclasses.replace(BYOLAConfig(), virtual_crop_scale=(1.0, 1.0), freq_scale=(1.0, 1.0),
                               time_scale=(1.0, 1.0))
    torch.testing.assert_close(RandomResizeCrop(unit, torch.Generator())(x), x, rtol=0, atol=1e-5)


def test_augment_views_are_seeded_and_post_normalized():
    x = SpectrogramStats.of(s := log_mel_spectrogram(tones([500.0, 1500.0, 4000.0, 700.0]),
                                                     BYOLAConfig())).apply(s)
    a1, a2 = AudioAugment(SMALL, seed=3).two_views(x)
    b1, b2 = AudioAugment(SMALL, seed=3).two_views(x)
    assert torch.equal(a1, b1) and torch.equal(a2, b2) and not torch.allclose(a1, a2)
    assert a1.shape == (4, 1, 64, 51)
    for view in (a1, a2):
        assert abs(float(view.mean())) < 1e-5 and abs(float(view.std()) - 1.0) < 1e-4


def test_audio_ntt2020_shape_and_mean_plus_max_pooling():
    encoder = AudioNTT2020(n_mels=64, feature_dim=32, channels=8).eval()
    x = torch.randn(2, 1, 64, 51)
    with torch.no_grad():
        y = encoder(x)
        assert y.shape == (2, 32)
        frames = encoder.fc(encoder.features(x).permute(0, 3, 2, 1).reshape(2, 6, 64))
    torch.testing.assert_close(y, frames.mean(1) + frames.amax(1))


def test_ema_update_is_exact_and_target_gets_no_gradients():
    model = BYOLA(SMALL)
    with torch.no_grad():
        for p in model.online_parameters():
            p.add_(torch.randn_like(p))
    online = [p.detach().clone() for p in
              list(model.online_encoder.parameters()) + list(model.online_projector.parameters())]
    target = [p.detach().clone() for p in model.target_parameters()]
    model.update_target()
    for p_t, o, t in zip(model.target_parameters(), online, target):
        torch.testing.assert_close(p_t, SMALL.tau * t + (1 - SMALL.tau) * o, rtol=0, atol=1e-6)
    x = torch.randn(4, 1, 64, 51)
    v1, v2 = AudioAugment(SMALL).two_views(x)
    model.train()
    loss = model.loss(v1, v2)
    loss.backward()
    assert all(not p.requires_grad and p.grad is None for p in model.target_parameters())
    assert all(p.grad is not None for p in model.online_parameters())


@pytest.mark.slow
def test_loss_falls_on_a_small_generated_set():
    freqs = np.geomspace(150.0, 6000.0, 16)
    x = log_mel_spectrogram(tones(freqs, seed=1), SMALL)
    x = SpectrogramStats.of(x).apply(x)
    model, augment = BYOLA(SMALL), AudioAugment(SMALL, seed=0)
    optimizer = model.make_optimizer()
    losses = [model.training_step(x, augment, optimizer) for _ in range(30)]
    assert np.mean(losses[-5:]) < 0.75 * np.mean(losses[:5]), losses


def test_bad_config_is_named():
    with pytest.raises(ValueError, match="n_mels: expected a multiple of 8"):
        BYOLAConfig(n_mels=60)
    with pytest.raises(ValueError, match="mixup_ratio"):
        BYOLAConfig(mixup_ratio=1.5)
