"""The residual policy's observation: what the robot knows at a policy step, as one vector.

    [ y_T (normalized), y_A (normalized), pose features (normalized), a_o / s_a, a_prev / s_a ]

y_T and y_A are the encoders' embeddings, the pose features those of the kNN library's keys
(`knn_keys.pose_features`: translation and tilt vector), each normalized as the library normalizes
its keys (divided by the largest pairwise distance), and then centred on the library's mean key
(distances are unchanged; the network gets inputs near zero). a_o is the offline (kNN) action of
this step and a_prev the action applied at the previous step (a_o + a_r), both divided by
`ACTION_SCALE`. Nothing here is simulator ground truth: a real robot has all of it.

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

    @property
    def tactile_dim(self) -> int:
        return len(self.tactile_center)

    @property
    def audio_dim(self) -> int:
        return len(self.audio_center)

    @property
    def size(self) -> int:
        return self.tactile_dim + self.audio_dim + POSE_SIZE + 12

    @classmethod
    def from_library(cls, library: DemoLibrary) -> "ObservationNormalizer":
        """The library's own normalization (its keys' scales), centred on its mean key."""
        divisor = library._pose_divisor * library.scales["pose"]
        pose_keys = library.normalized_keys("pose").astype(np.float64)
        return cls(tactile_center=library.normalized_keys("tactile").mean(axis=0)
                   * library.scales["tactile"], tactile_scale=library.scales["tactile"],
                   audio_center=library.normalized_keys("audio").mean(axis=0)
                   * library.scales["audio"], audio_scale=library.scales["audio"],
                   R_ref=library.R_ref, pose_center=pose_keys.mean(axis=0) * divisor,
                   pose_divisor=divisor)

    @classmethod
    def from_samples(cls, y_T: ArrayLike, y_A: ArrayLike, X_WE: ArrayLike) -> "ObservationNormalizer":
        """The library's normalization computed from samples (a base policy's rollout): each part
        divided by its largest pairwise distance, centred on its mean."""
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
        return cls(tactile_center=y_T.mean(axis=0), tactile_scale=scale(y_T),
                   audio_center=y_A.mean(axis=0), audio_scale=scale(y_A), R_ref=R_ref,
                   pose_center=raw.mean(axis=0), pose_divisor=divisor * pose_scale)

    def features(self, y_T: ArrayLike, y_A: ArrayLike, X_WE: ArrayLike) -> np.ndarray:
        """The normalized [y_T, y_A, pose] part (X_WE a RigidTransform or a (4, 4) matrix)."""
        pose = pose_features(X_WE, self.R_ref)[0]
        return np.concatenate([
            (np.asarray(y_T, np.float64).reshape(-1) - self.tactile_center) / self.tactile_scale,
            (np.asarray(y_A, np.float64).reshape(-1) - self.audio_center) / self.audio_scale,
            (pose - self.pose_center) / self.pose_divisor])

    def observation(self, features: ArrayLike, a_o: ArrayLike, a_prev: ArrayLike) -> np.ndarray:
        """The full observation (float32) from `features` and the two actions."""
        return np.concatenate([features, np.asarray(a_o, float) / ACTION_SCALE,
                               np.asarray(a_prev, float) / ACTION_SCALE]).astype(np.float32)

    def to_dict(self) -> dict:
        return {k: (np.asarray(v).tolist() if isinstance(v, np.ndarray) else v)
                for k, v in self.__dict__.items()}

    @classmethod
    def from_dict(cls, d: dict) -> "ObservationNormalizer":
        return cls(**d)
