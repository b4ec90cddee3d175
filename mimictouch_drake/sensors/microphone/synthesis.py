"""Contact-audio DSP for the simulated piezo contact microphone (numpy, scipy and numba; no Drake).

The microphone's sound is built from three parts, all linear and chunk-by-chunk continuous:

- impacts excite the fixture's damped modes: each mode is a two-pole resonator whose impulse
  response is `amplitude * r**n * sin(w * (n + 1))`, `r = exp(-1 / (decay_time * fs))`;
- sliding makes band-limited friction noise: white noise through a Butterworth band-pass,
  normalized to unit RMS, times an amplitude envelope;
- a white Gaussian noise floor.

Filter states are passed in and returned, so that synthesizing a stream in chunks gives exactly the
samples that one pass over the whole stream gives (`scipy.signal.lfilter` / `sosfilt` with `zi`).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy import signal


def resonator_coefficients(frequency: float, decay_time: float, amplitude: float,
                           sample_rate: float) -> tuple[np.ndarray, np.ndarray]:
    """(b, a) of a two-pole resonator: a unit impulse rings as `amplitude * r**n * sin(w (n+1))`.

    `frequency` in Hz (0 < f < sample_rate / 2), `decay_time` the 1/e time of the envelope in s.
    """
    w = 2.0 * np.pi * frequency / sample_rate
    r = np.exp(-1.0 / (decay_time * sample_rate))
    b = np.array([amplitude * np.sin(w), 0.0, 0.0])
    a = np.array([1.0, -2.0 * r * np.cos(w), r * r])
    return b, a


def friction_filter(band: tuple[float, float], sample_rate: float,
                    order: int = 2) -> tuple[np.ndarray, float]:
    """Second-order sections of a Butterworth band-pass and the RMS gain it has for white noise.

    Dividing the filtered white noise by the gain gives noise of unit RMS in the band.
    """
    sos = signal.butter(order, band, btype="bandpass", fs=sample_rate, output="sos")
    impulse = np.zeros(int(sample_rate))  # 1 s: the band-pass response has long died out
    impulse[0] = 1.0
    gain = float(np.sqrt(np.sum(signal.sosfilt(sos, impulse) ** 2)))
    return sos, gain


def ring_modes(excitation: np.ndarray, mode_b: np.ndarray, mode_a: np.ndarray,
               mode_zi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sum of the modes' responses to `excitation`, continuing from filter states `mode_zi`.

    `mode_b`, `mode_a`: (modes, 3) resonator coefficients; `mode_zi`: (modes, 2). Returns the
    summed response and the new states (each mode as `scipy.signal.lfilter(b, a, x, zi=zi)`
    computes it). When nothing excites the modes and they have died out, no filtering is done
    and the states are kept (the response is zero either way).
    """
    out = np.zeros_like(excitation)
    if not excitation.any() and not np.any(np.abs(mode_zi) > 1e-12):
        return out, mode_zi
    zf = np.array(mode_zi, dtype=float)
    _ResonatorBank(np.asarray(excitation, dtype=float), np.asarray(mode_b, dtype=float),
                   np.asarray(mode_a, dtype=float), zf, out)
    return out, zf


@njit(cache=True)
def _ResonatorBank(x, b, a, z, out):
    """Adds each second-order section (b[k], a[k], a[k, 0] = 1; transposed direct form II, state
    z[k], updated in place) run over `x` to `out`: one pass over the signal per mode, where a
    call to lfilter per mode costs more than its filtering on a chunk."""
    for k in range(b.shape[0]):
        b0, b1, b2, a1, a2 = b[k, 0], b[k, 1], b[k, 2], a[k, 1], a[k, 2]
        z0, z1 = z[k, 0], z[k, 1]
        for n in range(len(x)):
            y = b0 * x[n] + z0
            z0 = b1 * x[n] - a1 * y + z1
            z1 = b2 * x[n] - a2 * y
            out[n] += y
        z[k, 0], z[k, 1] = z0, z1


def friction_noise(white: np.ndarray | None, envelope: np.ndarray, sos: np.ndarray, gain: float,
                   sos_zi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Band-limited noise `envelope * bandpass(white) / gain`, continuing from `sos_zi`.

    Where the envelope is zero over the whole chunk, `white` may be None: the output is zero and
    the filter state is kept.
    """
    if not envelope.any():
        return np.zeros_like(envelope), sos_zi
    y, zf = signal.sosfilt(sos, white, zi=sos_zi)
    return envelope * (y / gain), zf


def impulse_train(positions: np.ndarray, heights: np.ndarray, size: int) -> np.ndarray:
    """A signal of `size` zeros with `heights` added at the integer sample `positions` (clipped)."""
    x = np.zeros(size)
    if len(positions):
        np.add.at(x, np.clip(positions, 0, size - 1), heights)
    return x


def interpolated_envelope(positions: np.ndarray, values: np.ndarray, size: int) -> np.ndarray:
    """Linear interpolation of `values` at fractional sample `positions` onto samples 0..size-1.

    Before the first position the first value is held, after the last the last one.
    """
    if len(positions) == 0:
        return np.zeros(size)
    return np.interp(np.arange(size, dtype=float), positions, values)
