"""The trained (or random) tactile and audio encoders, as one object the policy side uses.

`Encoders` holds the online encoders of a `byol.BYOL` (tactile images -> y_T) and a `byol_a.BYOLA`
(0.5 s audio windows -> y_A), with what inference needs besides weights: the image size and the
audio front end with its pre-normalization statistics. Inference is in eval mode under
`torch.inference_mode`, batched, deterministic.

Profiles (`PROFILES`): `paper` is the paper's setting (ResNet-50 at 256 x 256, 2048-d; AudioNTT2020
2048-d), for GPUs; `cpu` is ResNet-18 at 128 x 128 (512-d) and a 512-d AudioNTT2020, small enough to
run both encoders within a 15 Hz frame and to train on the 100-trajectory set on a 2-core machine.

On disk (`save_encoders` / `Encoders.load`) a directory holds ``encoders.pt``: a torch file with
``format``, ``schema_version``, ``profile``, both configs, both encoders' state dicts and the audio
statistics. `Encoders.identity` is the sha256 of that file's bytes (or ``random-<profile>-<seed>``),
which a demonstration library records so that keys and queries come from the same encoders.

torch only; no Drake imports.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import io
from dataclasses import dataclass
from pathlib import Path
from typing import Union

import numpy as np
import torch
from torch import nn

from mimictouch_drake.files import CheckFormat, SaveTorchAtomically
from mimictouch_drake.learning.byol import (BYOL, BYOLConfig, build_backbone, resize_square,
                                            resolve_device, to_float_images)
from mimictouch_drake.learning.byol_a import (BYOLA, BYOLAConfig, SpectrogramStats,
                                              build_audio_encoder, log_mel_spectrogram)

ENCODERS_FILE = "encoders.pt"
FORMAT = "mimictouch_drake.encoders"
SCHEMA_VERSION = 1


class EncodersError(ValueError):
    """An encoders file is missing, corrupt or of another format; the message names the file."""


@dataclass(frozen=True)
class EncoderProfile:
    """Network configurations and training defaults that go together."""

    name: str
    tactile: BYOLConfig
    audio: BYOLAConfig
    epochs: int  # training epochs `train-encoders` runs by default
    batch_size: int  # training batch size
    samples_per_epoch: int  # samples drawn (without replacement) per epoch; 0: every sample


PROFILES = {
    "cpu": EncoderProfile(
        name="cpu",
        tactile=BYOLConfig(backbone="resnet18", image_size=128, projector_hidden_dim=1024,
                           predictor_hidden_dim=1024),
        audio=BYOLAConfig(feature_dim=512, projector_hidden_dim=1024, predictor_hidden_dim=1024),
        # 8,400 sample steps: measured 5 samples/s at 1 thread on a shared, loaded 2-core machine
        # (~55 % of a core), i.e. about 15 min on an idle one at 1 thread, less at 2.
        epochs=3, batch_size=32, samples_per_epoch=2800),
    "paper": EncoderProfile(
        name="paper",
        tactile=BYOLConfig(backbone="resnet50", image_size=256),
        audio=BYOLAConfig(feature_dim=2048),
        epochs=100, batch_size=64, samples_per_epoch=0),
}


def profile_named(name: str) -> EncoderProfile:
    if name not in PROFILES:
        raise ValueError(f"profile: expected one of {sorted(PROFILES)}, got {name!r}")
    return PROFILES[name]


def config_from_dict(cls: type[BYOLConfig | BYOLAConfig], data: dict,
                     where: str) -> BYOLConfig | BYOLAConfig:
    """A BYOLConfig / BYOLAConfig from its `asdict`, naming `where` for unknown or invalid fields."""
    if not isinstance(data, dict):
        raise EncodersError(f"{where}: expected a dict of {cls.__name__} fields, got {type(data).__name__}")
    names = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise EncodersError(f"{where}: unknown {cls.__name__} fields {unknown}")
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
    try:
        return cls(**values)
    except (TypeError, ValueError) as e:
        raise EncodersError(f"{where}: {e}") from None


def _prepared_images(images: np.ndarray, size: int) -> torch.Tensor:
    if not isinstance(images, np.ndarray) or images.dtype != np.uint8 or images.ndim != 4 \
            or images.shape[-1] != 3:
        raise ValueError(f"tactile images: expected uint8 (N, H, W, 3), got "
                         f"{getattr(images, 'dtype', type(images).__name__)} "
                         f"{getattr(images, 'shape', '')}")
    return resize_square(to_float_images(images), size)


class Encoders:
    """Tactile and audio encoders for inference (see the module docstring)."""

    def __init__(self, *, profile: str, tactile_config: BYOLConfig, audio_config: BYOLAConfig,
                 tactile_encoder: nn.Module, audio_encoder: nn.Module, audio_stats: SpectrogramStats,
                 identity: str, device: Union[str, torch.device] = "cpu", batch_size: int = 64) -> None:
        self.profile, self.identity = profile, identity
        self.tactile_config, self.audio_config, self.audio_stats = tactile_config, audio_config, audio_stats
        self.device = resolve_device(device) if isinstance(device, str) else device
        self.batch_size = batch_size
        # Channels-last: one frame at one CPU thread took 18-19 ms instead of 22-35 ms on the idle
        # 2-core machine (benchmarks/encoder_speed.py --threads 1, docs/performance.md), with
        # bit-identical embeddings (tests/test_encoders.py).
        self.tactile_encoder = tactile_encoder.to(self.device,
                                                  memory_format=torch.channels_last).eval()
        self.audio_encoder = audio_encoder.to(self.device).eval()
        for p in list(self.tactile_encoder.parameters()) + list(self.audio_encoder.parameters()):
            p.requires_grad_(False)

    @property
    def tactile_dim(self) -> int:
        return self.tactile_config.feature_dim

    @property
    def audio_dim(self) -> int:
        return self.audio_config.feature_dim

    @classmethod
    def random(cls, profile: str = "cpu", seed: int = 0, device: str = "cpu") -> "Encoders":
        """Randomly initialised encoders of `profile` (weights from `seed`), identity statistics."""
        p = profile_named(profile)
        tactile_config = dataclasses.replace(p.tactile, seed=seed, device="cpu", pretrained_path=None)
        audio_config = dataclasses.replace(p.audio, seed=seed, device="cpu")
        torch.manual_seed(seed)
        tactile = build_backbone(tactile_config)
        torch.manual_seed(seed)
        audio = build_audio_encoder(audio_config)
        return cls(profile=profile, tactile_config=tactile_config, audio_config=audio_config,
                   tactile_encoder=tactile, audio_encoder=audio, audio_stats=SpectrogramStats(),
                   identity=f"random-{profile}-{seed}", device=device)

    @classmethod
    def from_models(cls, profile: str, tactile: BYOL, audio: BYOLA, audio_stats: SpectrogramStats,
                    identity: str, device: str = "cpu") -> "Encoders":
        """Inference copies of two trained learners' online encoders."""
        return cls(profile=profile, tactile_config=tactile.config, audio_config=audio.config,
                   tactile_encoder=copy.deepcopy(tactile.online_encoder).cpu(),
                   audio_encoder=copy.deepcopy(audio.online_encoder).cpu(), audio_stats=audio_stats,
                   identity=identity, device=device)

    def with_audio_stats(self, audio_stats: SpectrogramStats) -> "Encoders":
        """The same networks (shared, not copied) with another pre-normalization of the
        log-mels: a random baseline given a trained encoder's statistics differs from it by the
        weights alone. Its audio embeddings differ, so its identity does too (a library keyed by
        it is refused with the plain encoders; `save` and `load` give it a file's identity)."""
        other = copy.copy(self)
        other.audio_stats = audio_stats
        other.identity = (f"{self.identity}+audio_stats({audio_stats.mean:.9g},"
                          f"{audio_stats.std:.9g})")
        return other

    @classmethod
    def load(cls, directory: Union[str, Path], device: str = "cpu") -> "Encoders":
        """Reads `directory`/encoders.pt; a missing, corrupt or foreign file raises EncodersError."""
        path = Path(directory) / ENCODERS_FILE
        if not path.is_file():
            raise EncodersError(f"{path}: no encoders file (train with `mimictouch train-encoders`)")
        data = path.read_bytes()
        try:
            state = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
        except Exception as e:  # torch raises several types for a truncated or foreign file
            raise EncodersError(f"{path}: not a readable encoders file (truncated or corrupt?): "
                                f"{type(e).__name__}: {e}") from None
        if not isinstance(state, dict):
            raise EncodersError(f"{path}: expected a dict of the encoders' state, got "
                                f"{type(state).__name__}")
        CheckFormat(path, state.get("format"), state.get("schema_version"), format=FORMAT,
                    versions=SCHEMA_VERSION, error=EncodersError)
        for key in ("profile", "tactile_config", "audio_config", "tactile_state", "audio_state",
                    "audio_mean", "audio_std"):
            if key not in state:
                raise EncodersError(f"{path}: {key}: missing")
        tactile_config = dataclasses.replace(
            config_from_dict(BYOLConfig, state["tactile_config"], f"{path}: tactile_config"),
            pretrained_path=None, device="cpu")
        audio_config = dataclasses.replace(
            config_from_dict(BYOLAConfig, state["audio_config"], f"{path}: audio_config"), device="cpu")
        tactile, audio = build_backbone(tactile_config), build_audio_encoder(audio_config)
        for name, module, key in (("tactile", tactile, "tactile_state"), ("audio", audio, "audio_state")):
            try:
                module.load_state_dict(state[key])
            except (RuntimeError, TypeError, AttributeError) as e:
                raise EncodersError(f"{path}: {key}: does not fit the {name} config: {e}") from None
        try:
            stats = SpectrogramStats(float(state["audio_mean"]), float(state["audio_std"]))
        except (TypeError, ValueError) as e:
            raise EncodersError(f"{path}: audio_mean/audio_std: {e}") from None
        return cls(profile=str(state["profile"]), tactile_config=tactile_config,
                   audio_config=audio_config, tactile_encoder=tactile, audio_encoder=audio,
                   audio_stats=stats, identity=hashlib.sha256(data).hexdigest(), device=device)

    def save(self, directory: Union[str, Path]) -> Path:
        """Writes `directory`/encoders.pt atomically; returns its path (identity is unchanged here:
        `Encoders.load` of the file gives the sha256 identity)."""
        path = Path(directory) / ENCODERS_FILE
        tactile_config = dataclasses.replace(self.tactile_config, pretrained_path=None, device="cpu")
        audio_config = dataclasses.replace(self.audio_config, device="cpu")
        state = {"format": FORMAT, "schema_version": SCHEMA_VERSION, "profile": self.profile,
                 "tactile_config": dataclasses.asdict(tactile_config),
                 "audio_config": dataclasses.asdict(audio_config),
                 "tactile_state": {k: v.cpu().contiguous()  # the same bytes as before channels-last
                                  for k, v in self.tactile_encoder.state_dict().items()},
                 "audio_state": {k: v.cpu() for k, v in self.audio_encoder.state_dict().items()},
                 "audio_mean": self.audio_stats.mean, "audio_std": self.audio_stats.std}
        return SaveTorchAtomically(path, state)

    def embed_tactile(self, images: np.ndarray) -> np.ndarray:
        """uint8 (N, H, W, 3) tactile images -> float32 (N, tactile_dim)."""
        out = []
        with torch.inference_mode():
            for i in range(0, len(images), self.batch_size):
                x = _prepared_images(images[i:i + self.batch_size], self.tactile_config.image_size)
                x = x.to(self.device, memory_format=torch.channels_last)
                out.append(self.tactile_encoder(x).float().cpu().numpy())
        if not out:
            _prepared_images(images, self.tactile_config.image_size)  # still check what came in
            return np.zeros((0, self.tactile_dim), np.float32)
        return np.concatenate(out)

    def log_mels(self, windows: np.ndarray) -> np.ndarray:
        """float32 (N, window_samples) -> pre-normalized log-mels (N, n_mels, n_frames)."""
        return self.audio_stats.apply(log_mel_spectrogram(windows, self.audio_config))

    def embed_audio(self, windows: np.ndarray) -> np.ndarray:
        """float32 (N, 22050) windows (0.5 s at 44.1 kHz) -> float32 (N, audio_dim)."""
        x = self.log_mels(windows)
        out = []
        with torch.inference_mode():
            for i in range(0, len(x), self.batch_size):
                batch = torch.from_numpy(x[i:i + self.batch_size])[:, None].to(self.device)
                out.append(self.audio_encoder(batch).float().cpu().numpy())
        return np.concatenate(out) if out else np.zeros((0, self.audio_dim), np.float32)
