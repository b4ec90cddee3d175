"""Training the tactile (BYOL) and audio (BYOL-A) encoders on a demonstration dataset, resumably.

`train_encoders(dataset, out_dir, profile)` trains both learners side by side on every aligned sample
(a tactile frame and its 0.5 s audio window), one batch of each per step, and after every epoch
writes into `out_dir`, each file atomically:

    checkpoint.pt        everything needed to continue: both learners (online and target), both Adam
                         states, the augmentation generators, the mixup memory, the audio statistics,
                         the loss history and the number of finished epochs (format, schema version)
    encoders.pt          the inference encoders (`encoders.Encoders.load(out_dir)`)
    config.json          the training configuration (profile, both network configs, batch size, seed,
                         the dataset's sample count)
    training_curve.png   both losses per step and per epoch

Running it again on the same `out_dir` continues after the last finished epoch (an interrupted epoch
is run again from its start); the saved configuration must match the requested one (apart from the
number of epochs), and a corrupt checkpoint is an error naming the file, never silently restarted.

Before training, tactile frames are resized once to a square `train_image_side` (1.25 x image_size,
so the crops of at least 80 % of the area are not upsampled) and audio windows turned into log-mels
(pre-normalized with the training set's statistics), which keeps 7,000 samples in a few hundred MB.

torch only; no Drake imports.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterable, Optional, Union

import numpy as np
import torch

from mimictouch_drake.files import ConfigDifferences, SaveTorchAtomically, WriteAtomically
from mimictouch_drake.learning.byol import BYOL, TactileAugment, resize_square, to_float_images
from mimictouch_drake.learning.byol_a import (BYOLA, AudioAugment, SpectrogramStats,
                                              log_mel_spectrogram)
from mimictouch_drake.learning.encoders import EncoderProfile, Encoders, profile_named

if TYPE_CHECKING:
    from mimictouch_drake.data.trajectory import Trajectory

CHECKPOINT_FILE, CONFIG_FILE, CURVE_FILE = "checkpoint.pt", "config.json", "training_curve.png"
CHECKPOINT_FORMAT = "mimictouch_drake.encoder_training"
CHECKPOINT_SCHEMA_VERSION = 1


class CheckpointError(ValueError):
    """A training checkpoint is corrupt or belongs to another configuration; names the file."""


@dataclass
class TrainingData:
    """What the learners see: resized uint8 frames and pre-normalized log-mels, one row per sample."""

    images: np.ndarray  # (N, S, S, 3) uint8, S = train_image_side
    log_mels: np.ndarray  # (N, n_mels, n_frames) float32, pre-normalized
    audio_stats: SpectrogramStats

    def __len__(self) -> int:
        return len(self.images)


def train_image_side(profile: EncoderProfile) -> int:
    return int(math.ceil(1.25 * profile.tactile.image_size))


def prepare_training_data(trajectories: Iterable[Trajectory], profile: EncoderProfile, *,
                          where: str = "dataset",
                          progress: Optional[Callable] = None) -> TrainingData:
    """Frames resized to `train_image_side`, log-mels and their statistics, from `Trajectory`s.

    A window length or audio rate other than the profile's is an error naming the trajectory."""
    audio_cfg, side = profile.audio, train_image_side(profile)
    images, log_mels = [], []
    iterator = progress(trajectories) if progress else trajectories
    for i, traj in enumerate(iterator):
        if traj.audio.shape[1] != audio_cfg.window_samples or traj.audio_rate_hz != audio_cfg.input_rate:
            raise ValueError(f"{where}: trajectory {i}: audio windows of {traj.audio.shape[1]} samples "
                             f"at {traj.audio_rate_hz:g} Hz; the encoders expect "
                             f"{audio_cfg.window_samples} at {audio_cfg.input_rate:g} Hz")
        for k in range(0, len(traj), 64):
            x = resize_square(to_float_images(traj.tactile[k:k + 64]), side)
            images.append((x.clamp(0, 1) * 255.0).round().to(torch.uint8).permute(0, 2, 3, 1).numpy())
            log_mels.append(log_mel_spectrogram(traj.audio[k:k + 64], audio_cfg))
    if not images:
        raise ValueError(f"{where}: no samples to train on")
    log_mels = np.concatenate(log_mels)
    stats = SpectrogramStats.of(log_mels)
    return TrainingData(np.concatenate(images), stats.apply(log_mels), stats)


@dataclass
class TrainingReport:
    epochs: int  # finished epochs in out_dir now
    resumed_from: int  # finished epochs found in out_dir at the start (0: a fresh run)
    tactile_loss: float  # mean loss of the last epoch
    audio_loss: float
    samples_per_s: float  # samples (each through both learners) per second of this run's training
    wall_time_s: float  # this run, data preparation included
    out_dir: str
    samples: int  # training samples per epoch
    history: list = field(default_factory=list)  # per epoch: {"epoch", "tactile_loss", "audio_loss"}

    def asdict(self) -> dict:
        return dataclasses.asdict(self)


def _training_config(profile: EncoderProfile, samples: int) -> dict:
    """What must match between a checkpoint and a rerun (the epoch count may grow)."""
    return {"profile": profile.name, "tactile": dataclasses.asdict(profile.tactile),
            "audio": dataclasses.asdict(profile.audio), "batch_size": profile.batch_size,
            "samples_per_epoch": profile.samples_per_epoch, "dataset_samples": samples}


def _json_ready(value):
    return json.loads(json.dumps(value))  # tuples -> lists, as they come back from a file


def load_checkpoint(path: Path) -> dict:
    """Reads and checks a training checkpoint; CheckpointError names the file and what is wrong."""
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises several types for a truncated or foreign file
        raise CheckpointError(f"{path}: not a readable training checkpoint (truncated or corrupt?): "
                              f"{type(e).__name__}: {e}; delete it to start again") from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: format: expected {CHECKPOINT_FORMAT!r}")
    if state.get("schema_version") != CHECKPOINT_SCHEMA_VERSION:
        raise CheckpointError(f"{path}: schema_version: expected {CHECKPOINT_SCHEMA_VERSION}, got "
                              f"{state.get('schema_version')!r}")
    for key in ("config", "epoch", "tactile_model", "audio_model", "tactile_optimizer",
                "audio_optimizer", "tactile_generator", "audio_generator", "mixup_memory",
                "audio_mean", "audio_std", "history", "step_losses"):
        if key not in state:
            raise CheckpointError(f"{path}: {key}: missing")
    return state


def _check_config(path: Path, saved: dict, wanted: dict) -> None:
    diffs = ConfigDifferences(saved, wanted)
    if diffs:
        raise CheckpointError(f"{path}: the run in this folder has another configuration ("
                              + "; ".join(diffs[:4]) + "); use another --out, or the same settings "
                              "and dataset to resume")


def _write_curve(path: Path, step_losses: dict, history: list) -> None:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 3.5))
    axes = fig.subplots(1, 2)
    for ax, name, title in ((axes[0], "tactile", "tactile BYOL"), (axes[1], "audio", "audio BYOL-A")):
        losses = np.asarray(step_losses[name])
        ax.plot(np.arange(1, len(losses) + 1), losses, lw=0.8, alpha=0.6, label="step")
        if history:
            per_epoch = len(losses) / len(history)
            ax.plot([per_epoch * (h["epoch"]) for h in history], [h[f"{name}_loss"] for h in history],
                    "o-", label="epoch mean")
        ax.set_title(title)
        ax.set_xlabel("step")
        ax.set_ylabel("loss (2 - 2 cos, both directions)")
        ax.legend()
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100)
    WriteAtomically(path, buffer.getvalue())


def train_encoders(dataset: Union[str, Path, list], out_dir: Union[str, Path],
                   profile: Union[str, EncoderProfile] = "cpu", *, epochs: Optional[int] = None,
                   device: str = "cpu", seed: int = 0, progress: bool = True,
                   trajectories_where: str = "") -> TrainingReport:
    """Trains both encoders (see the module docstring); `dataset` is a file or a `Trajectory` list.

    `epochs` is the total wanted in `out_dir` (default: the profile's); a run that finds that many
    finished epochs already trains nothing and reports them."""
    from tqdm import tqdm

    from mimictouch_drake.data.dataset import read_dataset

    start_wall = time.perf_counter()
    profile = profile_named(profile) if isinstance(profile, str) else profile
    profile = dataclasses.replace(profile,
                                  tactile=dataclasses.replace(profile.tactile, seed=seed, device=device),
                                  audio=dataclasses.replace(profile.audio, seed=seed, device=device))
    epochs = profile.epochs if epochs is None else epochs
    if epochs < 1:
        raise ValueError(f"epochs: expected >= 1, got {epochs}")
    out = Path(out_dir)
    if isinstance(dataset, (str, Path)):
        where = str(dataset)
        trajectories = read_dataset(dataset, load_raw=False)
    else:
        where, trajectories = trajectories_where or "trajectories", dataset
    bar = (lambda xs: tqdm(xs, desc="prepare", unit="traj", leave=False)) if progress else None
    data = prepare_training_data(trajectories, profile, where=where, progress=bar)
    del trajectories
    config = _training_config(profile, len(data))
    # The device is where this run trains, not part of what must match on resume.
    for part in ("tactile", "audio"):
        config[part].pop("device")

    tactile, audio = BYOL(profile.tactile), BYOLA(profile.audio)
    tactile_opt, audio_opt = tactile.make_optimizer(), audio.make_optimizer()
    tactile_aug, audio_aug = TactileAugment(profile.tactile), AudioAugment(profile.audio)
    history: list = []
    step_losses = {"tactile": [], "audio": []}
    checkpoint_path = out / CHECKPOINT_FILE
    resumed_from = 0
    if checkpoint_path.exists():
        state = load_checkpoint(checkpoint_path)
        _check_config(checkpoint_path, state["config"], config)
        stats = SpectrogramStats(float(state["audio_mean"]), float(state["audio_std"]))
        if abs(stats.mean - data.audio_stats.mean) > 1e-4 * max(1.0, abs(stats.mean)):
            raise CheckpointError(f"{checkpoint_path}: audio statistics differ from this dataset's "
                                  "(another dataset of the same size?); use another --out")
        try:
            tactile.load_state_dict(state["tactile_model"])
            audio.load_state_dict(state["audio_model"])
            tactile_opt.load_state_dict(state["tactile_optimizer"])
            audio_opt.load_state_dict(state["audio_optimizer"])
            tactile_aug.generator.set_state(state["tactile_generator"])
            audio_aug.generator.set_state(state["audio_generator"])
        except (RuntimeError, ValueError, KeyError, TypeError) as e:
            raise CheckpointError(f"{checkpoint_path}: does not fit the configuration: {e}") from None
        memory = state["mixup_memory"]
        audio_aug.mixup.memory = None if memory.numel() == 0 else memory.to(audio.device)
        resumed_from = int(state["epoch"])
        history, step_losses = list(state["history"]), dict(state["step_losses"])
    WriteAtomically(out / CONFIG_FILE, (json.dumps(_json_ready(config), indent=2) + "\n").encode())

    n = len(data)
    per_epoch = n if profile.samples_per_epoch <= 0 else min(n, profile.samples_per_epoch)
    batch = min(profile.batch_size, per_epoch)
    if batch < 2:
        raise ValueError(f"{where}: {n} sample(s); BatchNorm training needs at least 2")
    trained_samples, train_time = 0, 0.0
    epoch_bar = tqdm(range(resumed_from, epochs), desc="epochs", unit="epoch", disable=not progress,
                     initial=resumed_from, total=epochs)
    for epoch in epoch_bar:
        t0 = time.perf_counter()
        torch.manual_seed(seed * 100_003 + epoch)  # dropout draws: a resumed epoch repeats exactly
        order = np.random.default_rng([seed, epoch]).permutation(n)[:per_epoch]
        batches = [order[i:i + batch] for i in range(0, per_epoch - batch + 1, batch)]
        losses = {"tactile": [], "audio": []}
        for index in tqdm(batches, desc=f"epoch {epoch + 1}", unit="batch", leave=False,
                          disable=not progress):
            index = np.sort(index)
            # On the training device before augmenting: the augmentations run where their input is.
            images = to_float_images(data.images[index]).to(tactile.device)
            log_mels = torch.from_numpy(data.log_mels[index]).to(audio.device)
            losses["tactile"].append(tactile.training_step(images, tactile_aug, tactile_opt))
            losses["audio"].append(audio.training_step(log_mels, audio_aug, audio_opt))
            trained_samples += len(index)
        train_time += time.perf_counter() - t0
        for name in losses:
            step_losses[name] = list(step_losses[name]) + losses[name]
        history.append({"epoch": epoch + 1, "tactile_loss": float(np.mean(losses["tactile"])),
                        "audio_loss": float(np.mean(losses["audio"]))})
        epoch_bar.set_postfix(tactile=f"{history[-1]['tactile_loss']:.3f}",
                              audio=f"{history[-1]['audio_loss']:.3f}")
        memory = audio_aug.mixup.memory
        SaveTorchAtomically(checkpoint_path, {
            "format": CHECKPOINT_FORMAT, "schema_version": CHECKPOINT_SCHEMA_VERSION,
            "config": _json_ready(config), "epoch": epoch + 1,
            "tactile_model": tactile.state_dict(), "audio_model": audio.state_dict(),
            "tactile_optimizer": tactile_opt.state_dict(), "audio_optimizer": audio_opt.state_dict(),
            "tactile_generator": tactile_aug.generator.get_state(),
            "audio_generator": audio_aug.generator.get_state(),
            "mixup_memory": torch.zeros(0) if memory is None else memory.cpu(),
            "audio_mean": data.audio_stats.mean, "audio_std": data.audio_stats.std,
            "history": history, "step_losses": step_losses})
        Encoders.from_models(profile.name, tactile, audio, data.audio_stats, identity="").save(out)
        _write_curve(out / CURVE_FILE, step_losses, history)
    last = history[-1] if history else {"tactile_loss": float("nan"), "audio_loss": float("nan")}
    return TrainingReport(epochs=len(history), resumed_from=resumed_from,
                          tactile_loss=last["tactile_loss"], audio_loss=last["audio_loss"],
                          samples_per_s=trained_samples / train_time if train_time > 0 else 0.0,
                          wall_time_s=time.perf_counter() - start_wall, out_dir=str(out),
                          samples=per_epoch, history=history)
