"""How good the tactile and audio embeddings are: nearest-neighbour retrieval of the contact phase.

Every aligned sample of a simulated demonstration carries the simulation's ground-truth contact
phase (0 no contact, 1 touching the rim, 2 sliding, 3 inserted; -1 unknown, which is left out).
The labelled samples are split by trajectory with a seed, so that no demonstration has samples on
both sides, and each held-out sample takes the majority phase of its k nearest training samples
(k = 1 by default; L2 distance on the features as they come, as the kNN policy compares
embeddings). Ties in the vote go to the tied phase with the nearest member.

Features compared, for touch and for sound separately:

* the trained encoders' embeddings (`Encoders.embed_tactile` / `embed_audio`);
* the embeddings of randomly initialized encoders of the same profile (`Encoders.random`): what
  the architecture gives before any learning. They get the trained encoders' pre-normalization
  of the log-mels (the training set's mean and standard deviation), which is statistics, not
  learning: so the two differ by their weights alone. (Without it, random audio embeddings of
  the raw log-mels retrieved the phase 0.08 less often on 10 held-out demos, 0.80 against 0.88,
  which had hidden that training lowered the audio retrieval: docs/learning.md);
* raw inputs: the tactile image downscaled (area averaging) to 32 x 24 pixels, and the window's
  log-mel spectrogram as the audio encoder's front end computes it (`byol_a.log_mel_spectrogram`
  with the encoders' config: 16 kHz, 64 ms window, 10 ms hop, 64 mel bins, 60-7,800 Hz), both
  flattened.

The accuracy of always answering the training set's most common phase (`majority_accuracy`) and
the per-phase counts of both parts are reported beside them, with each feature's per-phase
accuracy and its balanced accuracy (the mean over the phases that occur in the held-out part).

`plot_embeddings` draws the first two principal components of every feature, coloured by phase.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from mimictouch_drake.data.dataset import PHASES, Trajectory
from mimictouch_drake.files import WriteAtomically
from mimictouch_drake.learning.byol_a import BYOLAConfig, log_mel_spectrogram
from mimictouch_drake.learning.neighbours import nearest_rows, principal_basis

if TYPE_CHECKING:
    from tqdm import tqdm

    from mimictouch_drake.learning.encoders import Encoders

# The labelled phases (the dataset's PHASES without -1, unknown).
PHASE_LABELS = tuple(p for p in sorted(PHASES) if p >= 0)
# Raw tactile baseline: the image downscaled to this (width, height), 4:3 as the sensor's.
RAW_TACTILE_SIZE = (32, 24)

# The compared features, in the order the plot draws them (touch on one row, sound on the next).
FEATURES = ("tactile", "random_tactile", "raw_tactile", "audio", "random_audio", "raw_audio")


class EncoderEvalError(ValueError):
    """The data or encoders cannot be evaluated; the message says which and why."""


def labelled_indices(trajectories: list[Trajectory], where: str = "dataset", *,
                     audio: BYOLAConfig | None = None) -> list[np.ndarray]:
    """Per trajectory, the indices of its samples with a known phase (phase >= 0). The audio
    windows must be what the audio encoder takes (`audio.window_samples` at `audio.input_rate`:
    0.5 s at 44.1 kHz); other windows, or no labelled sample at all, raise EncoderEvalError
    naming `where`."""
    audio = audio or BYOLAConfig()
    for i, traj in enumerate(trajectories):
        if traj.audio_rate_hz != audio.input_rate or traj.audio.shape[1] != audio.window_samples:
            raise EncoderEvalError(
                f"{where}: trajectory {i}: audio: the encoders take windows of "
                f"{audio.window_samples} samples at {audio.input_rate:g} Hz, got "
                f"{traj.audio.shape[1]} samples at {traj.audio_rate_hz:g} Hz")
    indices = [np.flatnonzero(traj.phase >= 0) for traj in trajectories]
    if not any(len(k) for k in indices):
        raise EncoderEvalError(
            f"{where}: no labelled samples: every sample of its {len(trajectories)} trajectories "
            "has phase -1 (unknown); phase labels come from simulated human demonstrations "
            "(`mimictouch collect --source human`)")
    return indices


def split_by_trajectory(trajectory: np.ndarray, *, held_out_share: float = 0.3,
                        seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Boolean masks (train, held_out) over samples whose trajectory indices are `trajectory`:
    round(held_out_share x the number of trajectories) of them, at least one and at most all
    but one, drawn with `seed`, are held out whole."""
    if not 0.0 < held_out_share < 1.0:
        raise EncoderEvalError(f"held_out_share: expected a share in (0, 1), got {held_out_share}")
    ids = np.unique(trajectory)
    if len(ids) < 2:
        raise EncoderEvalError(
            f"split: the labelled samples come from {len(ids)} trajectory; held-out retrieval "
            "needs at least 2 trajectories with labelled samples")
    n_held = int(np.clip(round(held_out_share * len(ids)), 1, len(ids) - 1))
    held = np.random.default_rng(seed).permutation(ids)[:n_held]
    held_out = np.isin(trajectory, held)
    return ~held_out, held_out


def knn_predict(train_x: np.ndarray, train_y: np.ndarray, query_x: np.ndarray, *, k: int = 1,
                chunk: int = 512) -> np.ndarray:
    """The majority label of each query's k nearest training rows (L2); a tie goes to the tied
    label with the nearest member."""
    train_x = np.asarray(train_x, np.float64)
    query_x = np.asarray(query_x, np.float64)
    if train_x.ndim != 2 or query_x.ndim != 2 or train_x.shape[1] != query_x.shape[1]:
        raise EncoderEvalError(f"knn: expected (N, D) training and (M, D) query features, got "
                               f"{train_x.shape} and {query_x.shape}")
    if not 1 <= k <= len(train_x):
        raise EncoderEvalError(f"k: expected 1 .. {len(train_x)} (the training samples), got {k}")
    train_y = np.asarray(train_y)
    labels = train_y[nearest_rows(train_x, query_x, k, chunk=chunk)]  # nearest first
    predictions = np.empty(len(query_x), train_y.dtype)
    for row, neighbours in enumerate(labels):
        values, counts = np.unique(neighbours, return_counts=True)
        tied = values[counts == counts.max()]
        predictions[row] = neighbours[np.isin(neighbours, tied)][0]
    return predictions


def retrieval_scores(predicted: np.ndarray, truth: np.ndarray) -> dict:
    """Accuracy, balanced accuracy and per-phase accuracy (recall) of `predicted` phases."""
    per_phase = {}
    for p in PHASE_LABELS:
        mask = truth == p
        per_phase[PHASES[p]] = float(np.mean(predicted[mask] == p)) if mask.any() else None
    present = [v for v in per_phase.values() if v is not None]
    return {"accuracy": float(np.mean(predicted == truth)),
            "balanced_accuracy": float(np.mean(present)),
            "per_phase_accuracy": per_phase}


def phase_counts(phase: np.ndarray) -> dict:
    return {PHASES[p]: int(np.sum(phase == p)) for p in PHASE_LABELS}


def raw_tactile_features(images: np.ndarray) -> np.ndarray:
    """Each image downscaled to RAW_TACTILE_SIZE by area averaging, in [0, 1], flattened."""
    return np.stack([cv2.resize(im, RAW_TACTILE_SIZE, interpolation=cv2.INTER_AREA).reshape(-1)
                     for im in images]).astype(np.float32) / 255.0


def raw_audio_features(windows: np.ndarray, audio: BYOLAConfig | None = None) -> np.ndarray:
    """Each window's log-mel spectrogram (the audio encoder's front end with the config `audio`,
    BYOL-A's by default, before its normalization), flattened."""
    return log_mel_spectrogram(windows, audio or BYOLAConfig()).reshape(len(windows), -1)


def _embed(embed, inputs: np.ndarray, dim: int, what: str, batch: int, progress) -> np.ndarray:
    parts = []
    for start in range(0, len(inputs), batch):
        y = np.asarray(embed(inputs[start:start + batch]))
        n = len(inputs[start:start + batch])
        if y.shape != (n, dim):
            raise EncoderEvalError(f"{what}: expected embeddings of shape ({n}, {dim}) (the "
                                   f"encoders' declared dimension), got {y.shape}")
        if not np.all(np.isfinite(y)):
            raise EncoderEvalError(f"{what}: the embeddings contain NaN or infinite values")
        parts.append(y.astype(np.float32))
        if progress is not None:
            progress.update(n)
    return np.concatenate(parts)


def embed(encoders: Encoders, tactile: np.ndarray, audio: np.ndarray, *,
          name: str = "encoders", batch: int = 64,
          progress: tqdm | None = None) -> dict[str, np.ndarray]:
    """{"tactile": (N, tactile_dim), "audio": (N, audio_dim)} embeddings of N images and N audio
    windows; an embedding of another shape than the encoders declare raises EncoderEvalError
    naming `name`. `progress`: an optional tqdm-like bar, advanced by samples."""
    return {"tactile": _embed(encoders.embed_tactile, tactile, encoders.tactile_dim,
                              f"{name} ({encoders.identity}): tactile", batch, progress),
            "audio": _embed(encoders.embed_audio, audio, encoders.audio_dim,
                            f"{name} ({encoders.identity}): audio", batch, progress)}


@dataclass
class EncoderEvaluation:
    """The features of every labelled sample, the split, and the retrieval scores."""

    features: dict[str, np.ndarray]  # FEATURES -> (N, D)
    phase: np.ndarray  # (N,)
    trajectory: np.ndarray  # (N,)
    held_out: np.ndarray  # (N,) bool
    report: dict


def evaluate_features(features: dict[str, np.ndarray], phase: np.ndarray, trajectory: np.ndarray,
                      *, k: int = 1, held_out_share: float = 0.3,
                      seed: int = 0) -> EncoderEvaluation:
    """k-NN retrieval of `phase` on held-out trajectories for each entry of `features`."""
    phase, trajectory = np.asarray(phase), np.asarray(trajectory)
    for name, x in features.items():
        if x.ndim != 2 or len(x) != len(phase):
            raise EncoderEvalError(f"{name}: expected ({len(phase)}, D) features, got {x.shape}")
    train, held_out = split_by_trajectory(trajectory, held_out_share=held_out_share, seed=seed)
    majority = PHASE_LABELS[int(np.argmax([np.sum(phase[train] == p) for p in PHASE_LABELS]))]
    report = {
        "k": k, "distance": "L2", "seed": seed, "held_out_share": held_out_share,
        "train_trajectories": sorted(int(i) for i in np.unique(trajectory[train])),
        "held_out_trajectories": sorted(int(i) for i in np.unique(trajectory[held_out])),
        "train_samples": int(train.sum()), "held_out_samples": int(held_out.sum()),
        "train_phase_counts": phase_counts(phase[train]),
        "held_out_phase_counts": phase_counts(phase[held_out]),
        "majority_phase": PHASES[majority],
        "majority_accuracy": float(np.mean(phase[held_out] == majority)),
    }
    details = {}
    for name, x in features.items():
        predicted = knn_predict(x[train], phase[train], x[held_out], k=k)
        scores = retrieval_scores(predicted, phase[held_out])
        report[f"{name}_accuracy"] = scores["accuracy"]
        details[name] = {"dim": int(x.shape[1]), **scores}
    report["details"] = details
    return EncoderEvaluation(features, phase, trajectory, held_out, report)


def evaluate_encoders(trajectories: list[Trajectory], encoders: Encoders,
                      random_encoders: Encoders, *, k: int = 1, held_out_share: float = 0.3,
                      seed: int = 0, where: str = "dataset",
                      progress: tqdm | None = None) -> EncoderEvaluation:
    """Phase retrieval with `encoders`' embeddings, `random_encoders`' (random initialization of
    the same profile) and the raw baselines. The report has `<feature>_accuracy` for every name
    in FEATURES, the counts and the majority baseline, and the encoders' identities."""
    indices = labelled_indices(trajectories, where, audio=encoders.audio_config)
    if (random_encoders.tactile_dim, random_encoders.audio_dim) != \
            (encoders.tactile_dim, encoders.audio_dim):
        raise EncoderEvalError(
            f"random encoders ({random_encoders.identity}) have dims (tactile "
            f"{random_encoders.tactile_dim}, audio {random_encoders.audio_dim}), the evaluated "
            f"encoders ({encoders.identity}) (tactile {encoders.tactile_dim}, audio "
            f"{encoders.audio_dim}): the baseline must be of the same profile")
    random_identity = random_encoders.identity  # what the report names (its weights)
    random_encoders = random_encoders.with_audio_stats(encoders.audio_stats)
    parts = {name: [] for name in FEATURES}
    for traj, keep in zip(trajectories, indices):  # one trajectory's samples at a time
        if not len(keep):
            continue
        tactile, audio = traj.tactile[keep], traj.audio[keep]
        trained = embed(encoders, tactile, audio, name="encoders", progress=progress)
        baseline = embed(random_encoders, tactile, audio, name="random encoders",
                         progress=progress)
        for name, x in (("tactile", trained["tactile"]), ("random_tactile", baseline["tactile"]),
                        ("raw_tactile", raw_tactile_features(tactile)),
                        ("audio", trained["audio"]), ("random_audio", baseline["audio"]),
                        ("raw_audio", raw_audio_features(audio, encoders.audio_config))):
            parts[name].append(x)
    features = {name: np.concatenate(x) for name, x in parts.items()}
    phase = np.concatenate([traj.phase[keep] for traj, keep in zip(trajectories, indices)])
    trajectory = np.concatenate([np.full(len(keep), i) for i, keep in enumerate(indices)])
    evaluation = evaluate_features(features, phase.astype(np.int64), trajectory, k=k,
                                   held_out_share=held_out_share, seed=seed)
    evaluation.report.update({"encoders": encoders.identity, "profile": encoders.profile,
                              "random_encoders": random_identity,
                              "audio_statistics": [encoders.audio_stats.mean,
                                                   encoders.audio_stats.std],
                              "trajectories": len(trajectories),
                              "labelled_samples": len(phase)})
    return evaluation


_PHASE_COLOURS = {0: "#4c72b0", 1: "#dd8452", 2: "#55a868", 3: "#c44e52"}
_TITLES = {"tactile": "tactile, trained", "random_tactile": "tactile, random init",
           "raw_tactile": "tactile, raw pixels", "audio": "audio, trained",
           "random_audio": "audio, random init", "raw_audio": "audio, raw log-mel"}


def principal_components(x: np.ndarray, n: int = 2, *, seed: int = 0) -> np.ndarray:
    """The projection of the rows of `x` on their first `n` principal components (randomized
    subspace iteration: `learning.neighbours.principal_basis` with four power iterations)."""
    x = np.asarray(x, np.float64)
    mean = x.mean(axis=0)
    return (x - mean) @ principal_basis(x, mean, n, seed, power_iterations=4)


def plot_embeddings(evaluation: EncoderEvaluation, path: str | Path) -> Path:
    """A PNG of every feature's first two principal components, coloured by phase, held-out
    samples as crosses, each panel titled with its retrieval accuracy (written atomically)."""
    from matplotlib.figure import Figure

    path = Path(path)
    if path.suffix.lower() != ".png":
        raise EncoderEvalError(f"{path}: the plot is written as PNG; give a .png file name")
    names = list(evaluation.features)
    if not names:
        raise EncoderEvalError("plot: no features to draw")
    columns = min(3, len(names))
    rows = -(-len(names) // columns)
    figure = Figure(figsize=(4.2 * columns, 3.8 * rows), layout="constrained")
    axes = figure.subplots(rows, columns, squeeze=False).ravel()
    for ax, name in zip(axes, names):
        xy = principal_components(evaluation.features[name])
        for p in PHASE_LABELS:
            for held, marker in ((False, "."), (True, "x")):
                mask = (evaluation.phase == p) & (evaluation.held_out == held)
                ax.scatter(xy[mask, 0], xy[mask, 1], s=10 if held else 8, marker=marker,
                           c=_PHASE_COLOURS[p], alpha=0.7, linewidths=0.8,
                           label=f"{PHASES[p]}{' (held out)' if held else ''}")
        accuracy = evaluation.report.get(f"{name}_accuracy")
        ax.set_title(f"{_TITLES.get(name, name)}" +
                     (f": {evaluation.report['k']}-NN {100 * accuracy:.0f}%" if accuracy is not None
                      else ""), fontsize=10)
        ax.set_xlabel("PC 1")
        ax.set_ylabel("PC 2")
    for ax in axes[len(names):]:
        ax.set_axis_off()
    handles, labels = axes[0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="outside lower center", ncol=4, fontsize=8, markerscale=2)
    figure.suptitle(f"Embeddings coloured by contact phase (majority baseline "
                    f"{100 * evaluation.report['majority_accuracy']:.0f}%)")
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=110)
    WriteAtomically(path, buffer.getvalue())
    return path
