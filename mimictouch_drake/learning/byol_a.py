"""BYOL-A for contact-microphone audio (MimicTouch, appendix "Representation Learning").

BYOL for Audio (Niizumi et al., 2021) learns from one clip at a time: two augmented views of the same
log-mel spectrogram, the BYOL learner of `byol.BootstrapNetworks` (projector, predictor, EMA target,
symmetric loss; reused here, not copied).

The pipeline, with the parameters of the issue and the BYOL-A reference configuration:

* front end (`log_mel_spectrogram`): 0.5 s windows at 44.1 kHz resampled to 16 kHz (librosa, soxr),
  librosa's mel power spectrogram with a 64 ms window (n_fft 1024), 10 ms hop (160), 64 mel bins from
  60 to 7,800 Hz, then log(mel + eps): 64 x 51 per window.
* pre-normalization (`SpectrogramStats`): one mean and standard deviation over the training set's
  log-mels, kept with the weights and applied at inference too.
* augmentation (`AudioAugment`, training only): log-mixup-exp with a memory of earlier clips
  (`LogMixupExp`), a random resize crop in frequency and time (`RandomResizeCrop`), and
  post-normalization of the augmented batch (`normalize_batch`).
* encoder (`AudioNTT2020`): three conv blocks (3x3 conv, BatchNorm, ReLU, 2x2 max-pool), an MLP applied
  to every time step, then mean plus max over time; `feature_dim` wide (2048 in the paper).

torch, librosa and numpy only; no Drake imports.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Optional, Tuple, Union

import librosa
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from mimictouch_drake.learning.byol import BootstrapNetworks

SpectrogramInput = Union[np.ndarray, torch.Tensor]

LOG_EPS = float(np.finfo(np.float32).eps)  # added to the mel power before the log


@dataclass
class BYOLAConfig:
    """Every BYOL-A hyperparameter, with defaults (the BYOL-A reference config unless noted)."""

    input_rate: float = 44100.0  # Hz of the microphone windows (the dataset's audio_rate_hz)
    window_samples: int = 22050  # samples per window: 0.5 s at 44.1 kHz (the paper's segmentation)
    sample_rate: int = 16000  # Hz the windows are resampled to before the spectrogram
    n_fft: int = 1024  # STFT window: 64 ms at 16 kHz
    hop_length: int = 160  # STFT hop: 10 ms at 16 kHz
    n_mels: int = 64  # mel bins
    f_min: float = 60.0  # lowest mel frequency (Hz)
    f_max: float = 7800.0  # highest mel frequency (Hz)
    feature_dim: int = 2048  # AudioNTT2020 output width d (the paper: 2048)
    conv_channels: int = 64  # channels of the three conv blocks
    dropout: float = 0.3  # dropout between the two MLP layers (training only)
    projector_hidden_dim: int = 4096  # projector MLP hidden width
    projector_output_dim: int = 256  # projection size
    predictor_hidden_dim: int = 4096  # predictor MLP hidden width
    tau: float = 0.99  # EMA rate: target = tau * target + (1 - tau) * online
    lr: float = 3e-4  # Adam learning rate
    weight_decay: float = 0.0  # Adam weight decay
    mixup_ratio: float = 0.4  # mixing weight lambda ~ U(0, mixup_ratio) of a remembered clip
    mixup_memory: int = 2048  # how many earlier clips the mixup remembers
    virtual_crop_scale: Tuple[float, float] = (1.0, 1.5)  # canvas size / spectrogram size (freq, time)
    freq_scale: Tuple[float, float] = (0.6, 1.5)  # crop height range as a fraction of n_mels
    time_scale: Tuple[float, float] = (0.6, 1.5)  # crop width range as a fraction of the frames
    seed: int = 0  # seeds weight init and the augmentation generator
    device: str = "cpu"  # "cpu", "cuda", "cuda:0", ... or "auto" (cuda when available)

    def __post_init__(self) -> None:
        for name in ("input_rate", "window_samples", "sample_rate", "n_fft", "hop_length", "n_mels",
                     "feature_dim", "conv_channels", "mixup_memory"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: expected > 0, got {getattr(self, name)}")
        if self.n_mels % 8:
            raise ValueError(f"n_mels: expected a multiple of 8 (three 2x2 pools), got {self.n_mels}")
        if not 0.0 <= self.f_min < self.f_max <= self.sample_rate / 2:
            raise ValueError(f"f_min, f_max: expected 0 <= f_min < f_max <= sample_rate / 2, got "
                             f"{self.f_min}, {self.f_max}")
        if not 0.0 <= self.tau <= 1.0:
            raise ValueError(f"tau: expected in [0, 1], got {self.tau}")
        if not 0.0 <= self.mixup_ratio <= 1.0:
            raise ValueError(f"mixup_ratio: expected in [0, 1], got {self.mixup_ratio}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout: expected in [0, 1), got {self.dropout}")
        for name in ("virtual_crop_scale", "freq_scale", "time_scale"):
            value = tuple(getattr(self, name))
            if len(value) != 2 or not 0.0 < value[0] <= value[1]:
                raise ValueError(f"{name}: expected (low, high) with 0 < low <= high, got {value}")
        if self.n_frames < 8:
            raise ValueError(f"window_samples: {self.window_samples} samples give {self.n_frames} "
                             "spectrogram frames; the encoder needs at least 8")

    @property
    def resampled_samples(self) -> int:
        return int(np.ceil(self.window_samples * self.sample_rate / self.input_rate))

    @property
    def n_frames(self) -> int:
        """Spectrogram frames per window (librosa's centred STFT)."""
        return 1 + self.resampled_samples // self.hop_length


def log_mel_spectrogram(windows: np.ndarray, config: BYOLAConfig) -> np.ndarray:
    """float32 (N, window_samples) at input_rate -> float32 (N, n_mels, n_frames) log-mel power."""
    windows = np.asarray(windows)
    if windows.dtype != np.float32:
        raise TypeError(f"audio windows: expected dtype float32, got {windows.dtype}")
    if windows.ndim != 2 or windows.shape[1] != config.window_samples:
        raise ValueError(f"audio windows: expected (N, {config.window_samples}) samples at "
                         f"{config.input_rate:g} Hz, got {windows.shape}")
    if not np.all(np.isfinite(windows)):
        raise ValueError("audio windows: contain NaN or infinite samples")
    y = librosa.resample(windows, orig_sr=config.input_rate, target_sr=config.sample_rate, axis=-1)
    # librosa.feature.melspectrogram's computation (centred STFT power, mel filter bank), with the
    # filter bank built once and applied by numpy's own loop: librosa's BLAS-backed einsum took
    # 30-50 ms per window here (0.2 ms this way) on a busy 2-core machine.
    power = np.abs(librosa.stft(y, n_fft=config.n_fft, hop_length=config.hop_length)) ** 2
    basis = _mel_basis(config.sample_rate, config.n_fft, config.n_mels, config.f_min, config.f_max)
    mel = np.einsum("mf,nft->nmt", basis, power, optimize=False)
    return np.log(mel + LOG_EPS).astype(np.float32)


@functools.lru_cache(maxsize=8)
def _mel_basis(sample_rate: int, n_fft: int, n_mels: int, f_min: float, f_max: float) -> np.ndarray:
    return librosa.filters.mel(sr=sample_rate, n_fft=n_fft, n_mels=n_mels, fmin=f_min, fmax=f_max)


@dataclass(frozen=True)
class SpectrogramStats:
    """Pre-normalization: one mean and standard deviation of the training set's log-mels."""

    mean: float = 0.0
    std: float = 1.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.mean) and np.isfinite(self.std) and self.std > 0):
            raise ValueError(f"SpectrogramStats: expected a finite mean and std > 0, got "
                             f"{self.mean}, {self.std}")

    @classmethod
    def of(cls, log_mels: np.ndarray) -> "SpectrogramStats":
        x = np.asarray(log_mels, np.float64)
        return cls(mean=float(x.mean()), std=float(max(x.std(), 1e-8)))

    def apply(self, log_mels: np.ndarray) -> np.ndarray:
        return ((np.asarray(log_mels, np.float32) - self.mean) / self.std).astype(np.float32)


def normalize_batch(x: torch.Tensor) -> torch.Tensor:
    """Post-normalization: zero mean, unit standard deviation over the whole augmented batch."""
    return (x - x.mean()) / (x.std() + 1e-8)


def _as_spectrograms(x: SpectrogramInput) -> torch.Tensor:
    """(N, F, T) or (N, 1, F, T) numpy / tensor -> float tensor (N, 1, F, T)."""
    if isinstance(x, np.ndarray):
        x = torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))
    if not isinstance(x, torch.Tensor) or not x.is_floating_point():
        raise TypeError(f"spectrograms: expected a float numpy array or tensor, got {type(x).__name__}")
    if x.ndim == 3:
        x = x[:, None]
    if x.ndim != 4 or x.shape[1] != 1:
        raise ValueError(f"spectrograms: expected (N, F, T) or (N, 1, F, T), got {tuple(x.shape)}")
    return x


class LogMixupExp:
    """Mixes each clip with a remembered earlier clip in the linear domain:
    log((1 - lambda) exp(x) + lambda exp(z)), lambda ~ U(0, ratio), z from the last `memory` clips.
    The memory starts empty (nothing is mixed until a batch has been seen) and fills with the clips
    passed to `remember`."""

    def __init__(self, ratio: float, memory: int, generator: torch.Generator) -> None:
        self.ratio, self.size, self.generator = ratio, memory, generator
        self.memory: Optional[torch.Tensor] = None

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        if self.memory is None or len(self.memory) == 0:
            return x
        n = x.shape[0]
        pick = torch.randint(len(self.memory), (n,), generator=self.generator)
        lam = (self.ratio * torch.rand(n, generator=self.generator)).view(n, 1, 1, 1).to(x)
        z = self.memory[pick].to(x)
        return torch.log((1.0 - lam) * torch.exp(x) + lam * torch.exp(z))

    def remember(self, x: torch.Tensor) -> None:
        x = x.detach()
        self.memory = x if self.memory is None else torch.cat([self.memory, x])
        self.memory = self.memory[-self.size:]


class RandomResizeCrop:
    """BYOL-A's random resize crop: the spectrogram sits centred on a zero canvas `virtual_crop_scale`
    times its size; a crop of (freq_scale x F, time_scale x T), clipped to the canvas, is taken at a
    random place and resized back to F x T (bicubic)."""

    def __init__(self, config: BYOLAConfig, generator: torch.Generator) -> None:
        self.config, self.generator = config, generator

    def _uniform(self, low: float, high: float) -> float:
        return low + (high - low) * float(torch.rand((), generator=self.generator))

    def _randint(self, high: int) -> int:
        return int(torch.randint(high + 1, (), generator=self.generator))

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        cfg = self.config
        n, _, f, t = x.shape
        cf, ct = int(round(f * cfg.virtual_crop_scale[0])), int(round(t * cfg.virtual_crop_scale[1]))
        canvas = x.new_zeros((n, 1, cf, ct))
        top0, left0 = (cf - f) // 2, (ct - t) // 2
        canvas[:, :, top0:top0 + f, left0:left0 + t] = x
        out = []
        for i in range(n):
            h = min(cf, max(1, int(round(f * self._uniform(*cfg.freq_scale)))))
            w = min(ct, max(1, int(round(t * self._uniform(*cfg.time_scale)))))
            top, left = self._randint(cf - h), self._randint(ct - w)
            crop = canvas[i:i + 1, :, top:top + h, left:left + w]
            out.append(F.interpolate(crop, size=(f, t), mode="bicubic", align_corners=True))
        return torch.cat(out)


class AudioAugment:
    """BYOL-A's views of pre-normalized log-mels: mixup, random resize crop, post-normalization.

    Deterministic given `seed` (`config.seed` by default): every random draw comes from one CPU
    generator. Each call of `two_views` remembers the batch for later mixups."""

    def __init__(self, config: BYOLAConfig, seed: Optional[int] = None) -> None:
        self.config = config
        self.generator = torch.Generator().manual_seed(config.seed if seed is None else seed)
        self.mixup = LogMixupExp(config.mixup_ratio, config.mixup_memory, self.generator)
        self.crop = RandomResizeCrop(config, self.generator)

    def view(self, x: SpectrogramInput) -> torch.Tensor:
        return normalize_batch(self.crop(self.mixup(_as_spectrograms(x))))

    def two_views(self, x: SpectrogramInput) -> Tuple[torch.Tensor, torch.Tensor]:
        x = _as_spectrograms(x)
        views = self.view(x), self.view(x)
        self.mixup.remember(x)
        return views


class AudioNTT2020(nn.Module):
    """BYOL-A's encoder: three conv blocks, an MLP on every time step, mean + max over time."""

    def __init__(self, n_mels: int = 64, feature_dim: int = 2048, channels: int = 64,
                 dropout: float = 0.3) -> None:
        super().__init__()
        blocks = []
        for c_in in (1, channels, channels):
            blocks += [nn.Conv2d(c_in, channels, 3, padding=1), nn.BatchNorm2d(channels),
                       nn.ReLU(inplace=True), nn.MaxPool2d(2)]
        self.features = nn.Sequential(*blocks)
        self.fc = nn.Sequential(nn.Linear(channels * (n_mels // 8), feature_dim), nn.ReLU(inplace=True),
                                nn.Dropout(dropout), nn.Linear(feature_dim, feature_dim),
                                nn.ReLU(inplace=True))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.features(x)  # (N, C, F/8, T/8)
        n, c, f, t = x.shape
        x = self.fc(x.permute(0, 3, 2, 1).reshape(n, t, f * c))  # (N, T/8, d)
        return x.mean(dim=1) + x.amax(dim=1)


def build_audio_encoder(config: BYOLAConfig) -> AudioNTT2020:
    return AudioNTT2020(config.n_mels, config.feature_dim, config.conv_channels, config.dropout)


class BYOLA(BootstrapNetworks):
    """BYOL-A: an AudioNTT2020 encoder in `BootstrapNetworks`; inputs are pre-normalized log-mels
    (N, F, T) or (N, 1, F, T)."""

    def __init__(self, config: Optional[BYOLAConfig] = None) -> None:
        super().__init__(config if config is not None else BYOLAConfig(), build_audio_encoder)

    def _prepare(self, x: SpectrogramInput) -> torch.Tensor:
        return _as_spectrograms(x).to(self.device)

    def training_step(self, log_mels: SpectrogramInput, augment: AudioAugment,
                      optimizer: torch.optim.Optimizer) -> float:
        """One BYOL-A step on a batch of pre-normalized log-mels: two augmented views, then `step`."""
        view1, view2 = augment.two_views(log_mels)
        return self.step(view1, view2, optimizer)
