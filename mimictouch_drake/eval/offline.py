"""Offline evaluation of the kNN policy: the paper's MSE on noisy test sets (appendix "Emulating the
physical environment" and "MSE Loss"), for one or several input weightings (the modality ablation),
and of other policies on the same observations (the MULSA baseline: `others`).

Noise, per test sample, seeded (one noisy copy of the test set serves every weighting, so the
settings are compared on the same observations):

* robot state: uniform noise in [-3 cm, +3 cm] on each axis of the end-effector translation;
* tactile image: Gaussian noise with sigma 100 on the pixel values (0-255), clipped to 0-255 and
  rounded back to uint8;
* audio: the window scaled from [-1, 1] to [0, 1] (s = (x + 1) / 2), Gaussian noise with sigma 0.4
  added, clipped to [0, 1] (as the pixels are clipped to their range), scaled back.

The noisy observations are embedded with the library's encoders and looked up in the library, and
given to each of the `others` (anything with `predict(y_T, y_A, X_WE) -> (n, 6) actions`, e.g. a
`MulsaPredictor`); the predicted actions are compared with the test trajectories' recorded ones by
the paper's MSE (`mimictouch_drake.learning.action_mse`), with the training set's (the library's)
action range for every predictor, so all are scored in the same units on one noisy copy of the
test set. A trajectory's last sample has no action (the dataset stores zeros there), so it is not
scored.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from mimictouch_drake.learning.action_mse import normalized_action_mse

if TYPE_CHECKING:
    from mimictouch_drake.data.trajectory import Trajectory
    from mimictouch_drake.learning.encoders import Encoders
    from mimictouch_drake.policies.knn.library import DemoLibrary

# The modality ablation (paper appendix, Table "ablation"): weights for (tactile, audio, pose).
ABLATION_WEIGHTS = {"none": (0.0, 0.0, 1.0), "T": (1.0, 0.0, 1.0), "A": (0.0, 1.0, 1.0),
                    "T+A": (1.0, 1.0, 1.0)}


class ActionPredictor(Protocol):
    """What `offline_mse` can score besides the library: actions from embedded observations."""

    def predict(self, y_T: np.ndarray, y_A: np.ndarray, X_WE: np.ndarray) -> np.ndarray:
        """(n, 6) actions for (n, tactile_dim), (n, audio_dim) embeddings and (n, 4, 4) poses."""


class ConstantAction:
    """The baseline that knows no observation: always the same action (e.g. the training set's
    mean, the constant with the least MSE on the training set)."""

    def __init__(self, action: np.ndarray):
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (6,) or not np.all(np.isfinite(a)):
            raise ValueError(f"ConstantAction: expected 6 finite numbers, got {action!r}")
        self.action = a

    def predict(self, y_T: np.ndarray, y_A: np.ndarray, X_WE: np.ndarray) -> np.ndarray:
        return np.tile(self.action, (len(X_WE), 1))


@dataclass(frozen=True)
class OfflineNoise:
    """The paper's test-set noise (defaults) or another level."""

    position: float = 0.03  # m, half-width of the uniform noise on each translation axis
    tactile_sigma: float = 100.0  # Gaussian sigma on pixel values 0-255
    audio_sigma: float = 0.4  # Gaussian sigma on audio scaled to [0, 1]

    def __post_init__(self):
        for name in ("position", "tactile_sigma", "audio_sigma"):
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"OfflineNoise.{name}: expected a finite value >= 0, got {v!r}")


def add_noise(tactile: np.ndarray, audio: np.ndarray, X_WE: np.ndarray, rng: np.random.Generator,
              noise: OfflineNoise = OfflineNoise()) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Noisy copies of (T, H, W, 3) uint8 images, (T, Wa) audio windows and (T, 4, 4) poses."""
    tactile = np.asarray(tactile)
    if tactile.dtype != np.uint8:
        raise ValueError(f"tactile: expected uint8 images, got {tactile.dtype}")
    noisy_images = np.clip(np.rint(tactile + rng.normal(0.0, noise.tactile_sigma, tactile.shape)),
                           0, 255).astype(np.uint8)
    scaled = (np.asarray(audio, dtype=np.float64) + 1.0) / 2.0
    scaled = np.clip(scaled + rng.normal(0.0, noise.audio_sigma, scaled.shape), 0.0, 1.0)
    noisy_audio = (2.0 * scaled - 1.0).astype(np.float32)
    X = np.array(X_WE, dtype=np.float64)
    X[:, :3, 3] += rng.uniform(-noise.position, noise.position, (len(X), 3))
    return noisy_images, noisy_audio, X


def offline_mse(library: DemoLibrary, trajectories: Iterable[Trajectory], encoders: Encoders, *,
                weights: dict | None = None, others: Mapping[str, ActionPredictor] | None = None,
                seed: int = 0, noise: OfflineNoise = OfflineNoise(),
                progress: bool = False) -> dict:
    """{setting name: MSE} of `library`'s predictions on noisy copies of `trajectories`, and of
    each of `others` (by its name) on the same noisy observations.

    `weights` maps setting names to (tactile, audio, pose) weights, e.g. `ABLATION_WEIGHTS`; None
    scores the library's own weights under the name "library". `encoders` must be the ones the
    library was built with, and those the `others` were trained on when they can say
    (`check_encoders`; ValueError naming both identities otherwise)."""
    library.check_encoders(encoders, where="offline-eval")
    others = dict(others or {})
    for name, other in others.items():
        if hasattr(other, "check_encoders"):
            other.check_encoders(encoders, where=f"offline-eval: {name}")
    trajectories = list(trajectories)
    if not trajectories:
        raise ValueError("offline-eval: no test trajectories")
    settings = {"library": library.weights} if weights is None else dict(weights)
    clash = sorted(set(settings) & set(others))
    if clash:
        raise ValueError(f"offline-eval: {clash} name both a weighting and another predictor")
    libraries = {name: library.with_weights(w) for name, w in settings.items()}
    rng = np.random.default_rng(seed)
    predicted = {name: [] for name in list(settings) + list(others)}
    truth = []
    if progress:
        from tqdm import tqdm

        trajectories = tqdm(trajectories, desc="offline-eval", unit="trajectory")
    for traj in trajectories:
        n = len(traj) - 1  # the last sample has no action
        if n < 1:
            continue
        images, audio, X = add_noise(traj.tactile[:n], traj.audio[:n], traj.X_WE[:n], rng, noise)
        y_T, y_A = encoders.embed_tactile(images), encoders.embed_audio(audio)
        for name, lib in libraries.items():
            predicted[name].extend(lib.query(y_T[i], y_A[i], X[i])[0] for i in range(n))
        for name, other in others.items():
            actions = np.asarray(other.predict(y_T, y_A, X), dtype=np.float64)
            if actions.shape != (n, 6):
                raise ValueError(f"offline-eval: {name} gave actions of shape {actions.shape} for "
                                 f"{n} observations; expected ({n}, 6)")
            predicted[name].extend(actions)
        truth.append(traj.action[:n])
    if not truth:
        raise ValueError("offline-eval: the test trajectories have no actions (one sample each)")
    truth = np.concatenate(truth)
    return {name: normalized_action_mse(np.array(p), truth, library.action_low, library.action_high)
            for name, p in predicted.items()}
