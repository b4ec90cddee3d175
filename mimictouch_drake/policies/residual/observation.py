"""The residual policy's observation: what the robot knows at a policy step, as one vector.

    [ y_T (normalized), y_A (normalized), pose features (normalized), a_o / s_a, a_prev / s_a ]

y_T and y_A are the encoders' embeddings, the pose features those of the kNN library's keys
(`knn_keys.pose_features`: translation and tilt vector), each normalized as the library normalizes
its keys (divided by the largest pairwise distance), and then centred on the library's mean key
(distances are unchanged; the network gets inputs near zero). a_o is the offline (kNN) action of
this step and a_prev the action applied at the previous step (a_o + a_r), both divided by
`ACTION_SCALE`. Nothing here is simulator ground truth: a real robot has all of it.

With `components` = m, each embedding part is instead its first m principal components over the
library's keys, each divided by its standard deviation there (whitened): the normalized
embeddings vary by less than 0.01 per component against the pose's 0.1-0.2, so in the full
1,042-wide observation the networks' first layers see the touch and the sound as near-constants;
whitened components are inputs of the pose's size (docs/residual.md, measured).

With no library (the scripted base policy of the tests), the normalization comes from a rollout
of the base policy (`ObservationNormalizer.from_samples`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from mimictouch_drake.policies.knn.keys import pose_features

if TYPE_CHECKING:
    from mimictouch_drake.policies.knn.library import DemoLibrary

ACTION_SCALE = np.array([0.005] * 3 + [0.05] * 3)  # m, rad: a typical demonstrated step
POSE_SIZE = 6


@dataclass
class ObservationNormalizer:
    """Centres and scales of the observation's parts (see the module docstring)."""

    tactile_center: np.ndarray
    tactile_scale: float
    audio_center: np.ndarray
    audio_scale: float
    R_ref: np.ndarray  # (3, 3): the library's reference rotation of the tilt vector
    pose_center: np.ndarray  # (6,) raw pose features' centre
    pose_divisor: np.ndarray  # (6,) raw pose features' divisor
    # (m, tactile_dim), (m, audio_dim): whitened principal directions, or None (the full parts)
    tactile_basis: np.ndarray | None = None
    audio_basis: np.ndarray | None = None

    def __post_init__(self):
        self.tactile_center = np.asarray(self.tactile_center, dtype=np.float64).reshape(-1)
        self.audio_center = np.asarray(self.audio_center, dtype=np.float64).reshape(-1)
        self.R_ref = np.asarray(self.R_ref, dtype=np.float64).reshape(3, 3)
        self.pose_center = np.asarray(self.pose_center, dtype=np.float64).reshape(POSE_SIZE)
        self.pose_divisor = np.asarray(self.pose_divisor, dtype=np.float64).reshape(POSE_SIZE)
        for name in ("tactile_scale", "audio_scale"):
            value = float(getattr(self, name))
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"observation.{name}: must be finite and > 0, got {value}")
            setattr(self, name, value)
        if not (np.all(np.isfinite(self.pose_divisor)) and np.all(self.pose_divisor > 0)):
            raise ValueError(f"observation.pose_divisor: must be > 0, got {self.pose_divisor}")
        for name, dim in (("tactile_basis", self.tactile_dim), ("audio_basis", self.audio_dim)):
            basis = getattr(self, name)
            if basis is None:
                continue
            basis = np.asarray(basis, dtype=np.float64)
            if basis.ndim != 2 or basis.shape[1] != dim or not np.all(np.isfinite(basis)):
                raise ValueError(f"observation.{name}: expected finite (m, {dim}) directions, "
                                 f"got shape {basis.shape}")
            setattr(self, name, basis)

    @property
    def tactile_dim(self) -> int:
        return len(self.tactile_center)

    @property
    def audio_dim(self) -> int:
        return len(self.audio_center)

    @property
    def size(self) -> int:
        parts = [len(b) if b is not None else d for b, d in
                 ((self.tactile_basis, self.tactile_dim), (self.audio_basis, self.audio_dim))]
        return sum(parts) + POSE_SIZE + 12

    @classmethod
    def from_library(cls, library: DemoLibrary, *,
                     components: int | None = None) -> "ObservationNormalizer":
        """The library's own normalization (its keys' scales), centred on its mean key; with
        `components`, each embedding part whitened onto its first principal directions."""
        divisor = library._pose_divisor * library.scales["pose"]
        pose_keys = library.normalized_keys("pose").astype(np.float64)
        tactile = library.normalized_keys("tactile").astype(np.float64)
        audio = library.normalized_keys("audio").astype(np.float64)
        return cls(tactile_center=tactile.mean(axis=0) * library.scales["tactile"],
                   tactile_scale=library.scales["tactile"],
                   audio_center=audio.mean(axis=0) * library.scales["audio"],
                   audio_scale=library.scales["audio"],
                   R_ref=library.R_ref, pose_center=pose_keys.mean(axis=0) * divisor,
                   pose_divisor=divisor, tactile_basis=WhitenedDirections(tactile, components),
                   audio_basis=WhitenedDirections(audio, components))

    @classmethod
    def from_samples(cls, y_T: ArrayLike, y_A: ArrayLike, X_WE: ArrayLike, *,
                     components: int | None = None) -> "ObservationNormalizer":
        """The library's normalization computed from samples (a base policy's rollout): each part
        divided by its largest pairwise distance, centred on its mean (and with `components`,
        whitened as `from_library` does)."""
        from mimictouch_drake.policies.knn.keys import chordal_mean_rotation, max_pairwise_distance

        y_T, y_A = np.asarray(y_T, np.float64), np.asarray(y_A, np.float64)
        X = np.asarray(X_WE, np.float64)
        R_ref = chordal_mean_rotation(X[:, :3, :3])
        raw = pose_features(X, R_ref)
        parts = [max_pairwise_distance(raw[:, s])[0] for s in (slice(0, 3), slice(3, 6))]
        parts = [p if p > 0 else 1.0 for p in parts]
        divisor = np.repeat(parts, 3)
        pose_scale = max_pairwise_distance(raw / divisor)[0] or 1.0
        scale = lambda a: max_pairwise_distance(a)[0] or 1.0  # noqa: E731
        s_T, s_A = scale(y_T), scale(y_A)
        return cls(tactile_center=y_T.mean(axis=0), tactile_scale=s_T,
                   audio_center=y_A.mean(axis=0), audio_scale=s_A, R_ref=R_ref,
                   pose_center=raw.mean(axis=0), pose_divisor=divisor * pose_scale,
                   tactile_basis=WhitenedDirections(y_T / s_T, components),
                   audio_basis=WhitenedDirections(y_A / s_A, components))

    def features(self, y_T: ArrayLike, y_A: ArrayLike, X_WE: ArrayLike) -> np.ndarray:
        """The normalized [y_T, y_A, pose] part (X_WE a RigidTransform or a (4, 4) matrix)."""
        pose = pose_features(X_WE, self.R_ref)[0]
        t = (np.asarray(y_T, np.float64).reshape(-1) - self.tactile_center) / self.tactile_scale
        a = (np.asarray(y_A, np.float64).reshape(-1) - self.audio_center) / self.audio_scale
        if self.tactile_basis is not None:
            t = self.tactile_basis @ t
        if self.audio_basis is not None:
            a = self.audio_basis @ a
        return np.concatenate([t, a, (pose - self.pose_center) / self.pose_divisor])

    def observation(self, features: ArrayLike, a_o: ArrayLike, a_prev: ArrayLike) -> np.ndarray:
        """The full observation (float32) from `features` and the two actions."""
        return np.concatenate([features, np.asarray(a_o, float) / ACTION_SCALE,
                               np.asarray(a_prev, float) / ACTION_SCALE]).astype(np.float32)

    def to_dict(self) -> dict:
        return {k: (np.asarray(v).tolist() if isinstance(v, np.ndarray) else v)
                for k, v in self.__dict__.items()}

    @classmethod
    def from_dict(cls, d: dict) -> "ObservationNormalizer":
        return cls(**d)  # a file from before the bases has none: the full parts


def WhitenedDirections(keys: ArrayLike, components: int | None) -> np.ndarray | None:
    """(m, d): the first m principal directions of `keys` (n, d), each divided by the standard
    deviation of the keys along it, so that the projected keys have unit variance (m at most the
    keys' rank); None when `components` is None."""
    if components is None:
        return None
    if isinstance(components, bool) or int(components) != components or components < 1:
        raise ValueError(f"components: must be an integer >= 1 or None, got {components!r}")
    keys = np.asarray(keys, np.float64)
    centred = keys - keys.mean(axis=0)
    _, singular, directions = np.linalg.svd(centred, full_matrices=False)
    std = singular / np.sqrt(max(len(keys) - 1, 1))
    keep = min(int(components), int(np.sum(std > 1e-9 * max(std[0], 1e-300))))
    if keep < 1:
        raise ValueError("components: the keys do not vary; no principal direction to keep")
    return directions[:keep] / std[:keep, None]
