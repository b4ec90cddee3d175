"""Temporally correlated exploration noise for SAC's episodes: Gaussian noise with a power-law
spectrum (power ~ 1 / f^exponent), unit variance at every step.

SAC explores with noise drawn afresh at each step (exponent 0, white). At 15 policy steps a
second a white residual averages out within a few steps, so the episodes never try a correction
held for a while (a steadier push down, a lean kept for a second), which is what a residual on
top of the kNN has to find. Eberhard et al. (ICLR 2023, "Pink noise is all you need") measured
that pink noise (exponent 1) in place of SAC's white noise explores better on average over many
control tasks; the off-policy updates do not change (the critics learn from whatever actions were
taken). Here the episode's eps sequence is drawn at once from its noise seed, then used as SAC's
u = tanh(mu + std * eps_t).
"""

from __future__ import annotations

import numpy as np
import torch


def ColoredNoise(generator: torch.Generator, length: int, size: int,
                 exponent: float) -> np.ndarray:
    """(length, size) Gaussian noise, each column with power spectrum ~ 1 / f^exponent and
    variance 1 at every step (exactly, in expectation), from `generator`. Exponent 0 is white
    noise, 1 pink, 2 red (Brownian-like); the lowest frequency is 1 / length (no drift beyond
    the sequence)."""
    if isinstance(length, bool) or int(length) != length or length < 1:
        raise ValueError(f"ColoredNoise: length must be an integer >= 1, got {length!r}")
    if not (np.isfinite(exponent) and 0.0 <= exponent <= 2.0):
        raise ValueError(f"ColoredNoise: exponent must be in [0, 2], got {exponent!r}")
    n = int(length)
    if n == 1:
        return torch.randn((1, size), generator=generator, dtype=torch.float64).numpy()
    f = np.fft.rfftfreq(n)
    f[0] = f[1]  # the constant term gets the lowest frequency's weight
    s = f ** (-exponent / 2.0)
    real = torch.randn((size, len(f)), generator=generator, dtype=torch.float64).numpy()
    imag = torch.randn((size, len(f)), generator=generator, dtype=torch.float64).numpy()
    # The constant term (and the Nyquist term of an even length) are real: draw them with the
    # variance of a complex term's real part plus its imaginary part.
    real[:, 0] *= np.sqrt(2.0)
    imag[:, 0] = 0.0
    real_terms = [0]
    if n % 2 == 0:
        real[:, -1] *= np.sqrt(2.0)
        imag[:, -1] = 0.0
        real_terms.append(len(f) - 1)
    x = np.fft.irfft(s * (real + 1j * imag), n=n, axis=1)
    # Var(x_t) = (1/n^2) (sum over complex terms 4 s_k^2 ... ): each complex term 0 < k < n/2
    # contributes 4 s_k^2 / n^2, each real term 2 s_k^2 / n^2.
    weights = np.full(len(f), 4.0)
    weights[real_terms] = 2.0
    variance = float(np.sum(weights * s ** 2)) / n ** 2
    return (x / np.sqrt(variance)).T.copy()
