"""ContactMicrophoneConfig: the contact microphone's settings, one place for both sound systems.

The scenario's `microphone` section. `ContactMicrophone` reads all of it, and hands the
synthesis part to its `ContactSoundSynthesizer`; `validate()` checks every field, so a bad
value is reported as `microphone.field: ...` before any system is built.
"""

import math
from dataclasses import dataclass, field

from mimictouch_drake.validation import require, require_positive


@dataclass
class ContactMicrophoneConfig:
    # Audio sample rate, Hz (the paper's contact microphone: 44.1 kHz).
    sample_rate: float = 44100.0
    # Length of the audio window the policy sees, s (the paper: 0.5 s); a whole number of samples.
    window_duration: float = 0.5
    # Rate of new windows, Hz (the policy rate: each brings 1/15 s of new audio); sample_rate /
    # update_rate must be a whole number of samples.
    update_rate: float = 15.0
    # How often the fixture's contacts are sampled for synthesis, s (at most 1 / update_rate).
    contact_sample_period: float = 0.01
    # RMS of the Gaussian noise floor, full scale.
    noise_floor: float = 1e-4
    # Seed of the microphone's noise; the same seed gives the same samples.
    seed: int = 0
    # The fixture's damped modes that impacts ring: frequencies (Hz, below sample_rate / 2),
    # 1/e decay times (s) and peak ring amplitudes per unit impulse.
    mode_frequencies: list[float] = field(default_factory=lambda: [1200.0, 2700.0, 4900.0, 7300.0])
    mode_decay_times: list[float] = field(default_factory=lambda: [0.040, 0.030, 0.020, 0.012])
    mode_amplitudes: list[float] = field(default_factory=lambda: [1.0, 0.6, 0.4, 0.25])
    # Impulse height per N of normal-force rise (full scale / N); rises between samples below
    # impact_threshold (N) are not impacts.
    impact_gain: float = 0.005
    impact_threshold: float = 0.05
    # Friction-noise RMS per N m/s of friction drive (full scale s / (N m)), and the noise's pass
    # band [low, high], Hz.
    friction_gain: float = 0.05
    friction_band: list[float] = field(default_factory=lambda: [1000.0, 8000.0])
    # Distance over which the sound falls to half, m.
    attenuation_length: float = 0.1

    def validate(self, name: str = "microphone") -> None:
        require_positive(self, ("sample_rate", "window_duration", "update_rate",
                                "contact_sample_period", "attenuation_length"), name)
        for key in ("noise_floor", "impact_gain", "impact_threshold", "friction_gain"):
            value = getattr(self, key)
            require(math.isfinite(value) and value >= 0, f"{name}.{key}",
                    f"must be finite and >= 0, got {value}")
        require(int(self.seed) == self.seed and self.seed >= 0, f"{name}.seed",
                f"must be an integer >= 0, got {self.seed}")
        period = 1.0 / self.update_rate
        require(self.contact_sample_period <= period * (1 + 1e-9), f"{name}.contact_sample_period",
                f"({self.contact_sample_period} s) must be <= 1 / update_rate ({period} s)")
        chunk = _whole(self.sample_rate / self.update_rate, f"{name}.update_rate",
                       "sample_rate / update_rate samples per chunk")
        window = _whole(self.window_duration * self.sample_rate, f"{name}.window_duration",
                        "window_duration * sample_rate samples per window")
        require(window >= chunk, f"{name}.window_duration",
                f"the window ({self.window_duration} s, {window} samples) must hold at least one "
                f"update ({chunk} samples)")
        n = len(self.mode_frequencies)
        require(n > 0 and len(self.mode_decay_times) == n and len(self.mode_amplitudes) == n,
                f"{name}.mode_frequencies", "mode_frequencies, mode_decay_times and "
                "mode_amplitudes must be non-empty lists of the same length")
        require(all(0 < f < self.sample_rate / 2 for f in self.mode_frequencies),
                f"{name}.mode_frequencies",
                f"must be in (0, {self.sample_rate / 2}) Hz, got {self.mode_frequencies}")
        require(all(math.isfinite(d) and d > 0 for d in self.mode_decay_times),
                f"{name}.mode_decay_times", f"must be > 0 s, got {self.mode_decay_times}")
        require(all(math.isfinite(a) for a in self.mode_amplitudes), f"{name}.mode_amplitudes",
                f"must be finite, got {self.mode_amplitudes}")
        band = self.friction_band
        require(len(band) == 2 and 0 < band[0] < band[1] < self.sample_rate / 2,
                f"{name}.friction_band",
                f"must be [low, high] with 0 < low < high < {self.sample_rate / 2} Hz, got {band}")

    @property
    def chunk_size(self) -> int:
        """New samples per update (sample_rate / update_rate)."""
        return round(self.sample_rate / self.update_rate)

    @property
    def window_size(self) -> int:
        """Samples in a window (window_duration * sample_rate)."""
        return round(self.window_duration * self.sample_rate)


def _whole(value: float, name: str, what: str) -> int:
    n = round(value)
    require(n >= 1 and abs(value - n) <= 1e-6 * max(1.0, abs(value)), name,
            f"must give a whole number of samples ({what}), got {value} samples")
    return int(n)
