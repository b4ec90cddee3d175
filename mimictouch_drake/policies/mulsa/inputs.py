"""MulsaInputs: MULSA's inputs made exactly as the kNN library makes its keys (`knn/keys.py`).

The paper gives MULSA "the same sensor input (y_T, y_A, o_EE) as in the NN-based method". So each
observation becomes the library's normalized key: y_T and y_A divided by their largest pairwise
distance in the library, and the pose features (translation and tilt about the library's mean
rotation) divided by their part scales and then by theirs. `from_library` takes these numbers from
a `DemoLibrary`, whose `normalized_keys` are then the training inputs; `normalize` applies them to
new observations (a batch, e.g. the noisy test set, or the one observation of a policy tick).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from mimictouch_drake.policies.knn.keys import MODALITIES, POSE_SIZE, as_poses, pose_features

if TYPE_CHECKING:
    from pydrake.math import RigidTransform

    from mimictouch_drake.policies.knn.library import DemoLibrary


@dataclass(frozen=True)
class MulsaInputs:
    """The library's normalization of (y_T, y_A, X_WE) (see the module docstring)."""

    tactile_dim: int
    audio_dim: int
    scales: tuple[float, float, float]  # tactile, audio, pose: the largest pairwise distances
    R_ref: tuple[tuple[float, ...], ...]  # (3, 3) the library's mean rotation
    pose_part_scales: tuple[float, float]  # s_p (m) and s_r (rad)

    def __post_init__(self):
        for name in ("tactile_dim", "audio_dim"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"MulsaInputs.{name}: expected >= 1, got {getattr(self, name)!r}")
        for name, size in (("scales", 3), ("pose_part_scales", 2)):
            v = np.asarray(getattr(self, name), dtype=np.float64)
            if v.shape != (size,) or not np.all(np.isfinite(v)) or np.any(v <= 0):
                raise ValueError(f"MulsaInputs.{name}: expected {size} finite numbers > 0, got "
                                 f"{getattr(self, name)!r}")
        R = np.asarray(self.R_ref, dtype=np.float64)
        if R.shape != (3, 3) or not np.allclose(R.T @ R, np.eye(3), atol=1e-6):
            raise ValueError(f"MulsaInputs.R_ref: expected a 3 x 3 rotation matrix, got {R!r}")

    @classmethod
    def from_library(cls, library: DemoLibrary) -> "MulsaInputs":
        dims = library.dims
        return cls(tactile_dim=dims["tactile"], audio_dim=dims["audio"],
                   scales=tuple(float(library.scales[m]) for m in MODALITIES),
                   R_ref=tuple(tuple(float(x) for x in row) for row in library.R_ref),
                   pose_part_scales=tuple(float(s) for s in library.pose_part_scales))

    @property
    def dims(self) -> dict[str, int]:
        return {"tactile": int(self.tactile_dim), "audio": int(self.audio_dim), "pose": POSE_SIZE}

    def to_dict(self) -> dict:
        return {"tactile_dim": int(self.tactile_dim), "audio_dim": int(self.audio_dim),
                "scales": list(self.scales), "R_ref": [list(r) for r in self.R_ref],
                "pose_part_scales": list(self.pose_part_scales)}

    @classmethod
    def from_dict(cls, data: dict) -> "MulsaInputs":
        return cls(tactile_dim=int(data["tactile_dim"]), audio_dim=int(data["audio_dim"]),
                   scales=tuple(float(s) for s in data["scales"]),
                   R_ref=tuple(tuple(float(x) for x in r) for r in data["R_ref"]),
                   pose_part_scales=tuple(float(s) for s in data["pose_part_scales"]))

    def normalize(self, y_T: np.ndarray, y_A: np.ndarray,
                  X_WE: np.ndarray | RigidTransform) -> dict[str, np.ndarray]:
        """{input: (n, dim) float64} of n observations: (n, tactile_dim) and (n, audio_dim)
        embeddings (or one each) and (n, 4, 4) poses (or one, or a RigidTransform)."""
        X = as_poses(X_WE, "X_WE")
        n = len(X)
        out = {}
        for name, y, dim, scale in (("tactile", y_T, self.tactile_dim, self.scales[0]),
                                    ("audio", y_A, self.audio_dim, self.scales[1])):
            v = np.asarray(y, dtype=np.float64)
            v = v.reshape(1, -1) if v.ndim == 1 else v
            if v.shape != (n, dim) or not np.isfinite(v).all():
                raise ValueError(f"{name}: expected {n} finite embedding(s) of {dim} numbers for "
                                 f"the {n} pose(s), got shape {np.shape(y)}")
            out[name] = v / scale
        divisor = np.repeat(np.asarray(self.pose_part_scales), 3) * self.scales[2]
        out["pose"] = pose_features(X, np.asarray(self.R_ref)) / divisor
        return out
