"""The exploration noise of the residual's training episodes (rl/noise.py): unit variance at every
step, white or temporally correlated, reproducible, and what SAC's sampling does with it."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mimictouch_drake.rl.noise import ColoredNoise


def _draws(exponent: float, length: int, n: int = 3000) -> np.ndarray:
    g = torch.Generator().manual_seed(7)
    return np.stack([ColoredNoise(g, length, 6, exponent) for _ in range(n)])  # (n, T, 6)


@pytest.mark.parametrize("length", [100, 37])
@pytest.mark.parametrize("exponent", [0.0, 1.0, 2.0])
def test_every_step_has_unit_variance_whatever_the_colour(exponent, length):
    x = _draws(exponent, length)
    assert abs(x.mean()) < 0.05
    per_step = x.var(axis=(0, 2))
    assert np.all(np.abs(per_step - 1.0) < 0.1), per_step.round(3)


def test_pink_noise_holds_a_direction_for_a_while_and_white_noise_does_not():
    white, pink = _draws(0.0, 100), _draws(1.0, 100)
    lag1 = lambda x: float(np.mean(x[:, 1:] * x[:, :-1]))  # noqa: E731
    assert abs(lag1(white)) < 0.03
    assert lag1(pink) > 0.6
    # The average push over an episode: white noise averages out as 1/sqrt(T) = 0.1, pink keeps
    # about a third of a standard deviation (what a held correction needs).
    assert white.mean(axis=1).std() == pytest.approx(0.1, abs=0.02)
    assert pink.mean(axis=1).std() > 0.25


def test_the_same_seed_gives_the_same_noise_and_bad_arguments_are_named():
    a = ColoredNoise(torch.Generator().manual_seed(3), 50, 6, 1.0)
    b = ColoredNoise(torch.Generator().manual_seed(3), 50, 6, 1.0)
    c = ColoredNoise(torch.Generator().manual_seed(4), 50, 6, 1.0)
    assert np.array_equal(a, b) and not np.allclose(a, c)
    with pytest.raises(ValueError, match="exponent"):
        ColoredNoise(torch.Generator(), 50, 6, 3.0)
    with pytest.raises(ValueError, match="length"):
        ColoredNoise(torch.Generator(), 0, 6, 1.0)


def test_sac_sampling_uses_the_given_noise():
    from mimictouch_drake.rl.collect import StochasticActor

    torch.manual_seed(0)
    actor = StochasticActor(obs_size=5, hidden=(8,)).eval()
    obs, eps = np.arange(5.0), np.array([0.5, -1.0, 2.0, 0.0, 0.1, -0.3])
    u, std_u = actor.sample(obs, torch.Generator(), eps)
    with torch.no_grad():
        latent = actor.latent_pi(torch.as_tensor(obs, dtype=torch.float32)[None])
        mean = actor.mu(latent)[0].double()
        std = torch.exp(actor.log_std(latent)[0]).double()
    assert np.allclose(u, torch.tanh(mean + std * torch.as_tensor(eps)).numpy())


def test_a_checkpoint_from_before_a_setting_existed_resumes_at_its_default():
    from dataclasses import asdict

    from mimictouch_drake.rl.training import TrainingConfig, _check_settings

    now = {f"training.{k}": v for k, v in asdict(TrainingConfig()).items()}
    older = {k: v for k, v in now.items() if k != "training.exploration_noise_exponent"}
    _check_settings("checkpoint.pt", older, now)  # no error
    pink = {f"training.{k}": v for k, v in
            asdict(TrainingConfig(exploration_noise_exponent=1.0)).items()}
    with pytest.raises(ValueError, match="exploration_noise_exponent: saved 0.0, asked for 1.0"):
        _check_settings("checkpoint.pt", older, pink)
    with pytest.raises(ValueError, match="exploration_noise_exponent"):
        TrainingConfig(exploration_noise_exponent=2.5)
