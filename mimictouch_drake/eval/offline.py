"""Offline evaluation of the kNN policy: the paper's MSE on noisy test sets (appendix "Emulating the
physical environment" and "MSE Loss"), for one or several input weightings (the modality ablation).

Noise, per test sample, seeded (one noisy copy of the test set serves every weighting, so the
settings are compared on the same observations):

* robot state: uniform noise in [-3 cm, +3 cm] on each axis of the end-effector translation;
* tactile image: Gaussian noise with sigma 100 on the pixel values (0-255), clipped to 0-255 and
  rounded back to uint8;
* audio: the window scaled from [-1, 1] to [0, 1] (s = (x + 1) / 2), Gaussian noise with sigma 0.4
  added, clipped to [0, 1] (as the pixels are clipped to their range), scaled back.

The noisy observations are embedded with the library's encoders and looked up in the library; the
predicted actions are compared with the test trajectories' recorded ones by the paper's MSE
(`mimictouch_drake.learning.action_mse`), with the training set's (the library's) action range. A
trajectory's last sample has no action (the dataset stores zeros there), so it is not scored.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from mimictouch_drake.learning.action_mse import normalized_action_mse

if TYPE_CHECKING:
    from mimictouch_drake.data.trajectory import Trajectory
    from mimictouch_drake.learning.encoders import Encoders
    from mimictouch_drake.policies.knn.library import DemoLibrary

# The modality ablation (paper appendix, Table "ablation"): weights for (tactile, audio, pose).
ABLATION_WEIGHTS = {"none": (0.0, 0.0, 1.0), "T": (1.0, 0.0, 1.0), "A": (0.0, 1.0, 1.0),
                    "T+A": (1.0, 1.0, 1.0)}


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
                weights: dict | None = None, seed: int = 0,
                noise: OfflineNoise = OfflineNoise(), progress: bool = False) -> dict:
    """{setting name: MSE} of `library`'s predictions on noisy copies of `trajectories`.

    `weights` maps setting names to (tactile, audio, pose) weights, e.g. `ABLATION_WEIGHTS`; None
    scores the library's own weights under the name "library". `encoders` must be the ones the
    library was built with (ValueError naming both identities otherwise)."""
    library.check_encoders(encoders, where="offline-eval")
    trajectories = list(trajectories)
    if not trajectories:
        raise ValueError("offline-eval: no test trajectories")
    settings = {"library": library.weights} if weights is None else dict(weights)
    libraries = {name: library.with_weights(w) for name, w in settings.items()}
    rng = np.random.default_rng(seed)
    predicted = {name: [] for name in settings}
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
        truth.append(traj.action[:n])
    if not truth:
        raise ValueError("offline-eval: the test trajectories have no actions (one sample each)")
    truth = np.concatenate(truth)
    return {name: normalized_action_mse(np.array(p), truth, library.action_low, library.action_high)
            for name, p in predicted.items()}
