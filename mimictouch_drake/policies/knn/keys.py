"""The demonstration library's keys: the pose features, the weights of the three inputs and the
normalization by the largest pairwise distance.

Every aligned demonstration sample gives one key with three inputs (the paper's section 3.3):

* ``tactile``: y_T, the tactile encoder's embedding of the sample's tactile frame;
* ``audio``: y_A, the audio encoder's embedding of the 0.5 s window ending at the sample;
* ``pose``: the robot state o_EE, as six numbers ``[p_WE / s_p, r / s_r]``: the end-effector
  translation and the tilt vector r of ``R_ref^T R_WE``, where ``R_ref`` is the library's chordal
  mean rotation (the rotation nearest the mean of the rotation matrices): the rotation vector (axis
  times angle) of the shortest rotation taking ``R_ref``'s z axis to E's z axis, the peg's axis.
  The twist about the peg's axis is left out: the peg is a cylinder, so its yaw does not change the
  insertion, yet human demonstrations vary it by +/-15 degrees, and with it in the key it chose the
  neighbours (on Shift, a pose key with the full rotation succeeded in 1/4 rollouts, one with the
  translation alone in 3/4).
  Around the mean the vector has no wrap-around (roll-pitch-yaw would: a peg pointing down has roll
  near pi), and its length is the tilt angle. ``s_p`` (m) and ``s_r`` (rad) are the largest
  pairwise distances of the library's translations and tilt vectors, so that translation and tilt
  weigh alike inside the pose, as the paper's MSE treats them.

As the paper, each input is then divided by its largest pairwise distance in the library (so that
distance is 1 afterwards). That distance is computed exactly (in blocks of rows: memory
O(block * N), time O(N^2 D)) for up to `exact_limit` keys. Above that, it is the best of alternating
farthest-point passes (from each of the 8 keys farthest from the mean, then from each pass's far
end, until a pass finds no longer pair): a lower bound of the true largest distance and never below
half of it (any key's farthest key is at least half the diameter away); `max_pairwise_distance`
says which one it gave.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from pydrake.math import RigidTransform

MODALITIES = ("tactile", "audio", "pose")
POSE_SIZE = 6


def max_pairwise_distance(X: np.ndarray, *, exact_limit: int = 4096, starts: int = 8,
                          block: int = 512) -> tuple[float, bool]:
    """The largest Euclidean distance between two rows of X (N, D), and whether it is exact.

    Exact for N <= exact_limit (blocks of `block` rows against all, the best pair recomputed from its
    difference); otherwise the farthest-point lower bound of the module docstring, from the `starts`
    keys farthest from the mean."""
    X = np.asarray(X)
    if X.ndim != 2 or len(X) == 0:
        raise ValueError(f"max_pairwise_distance: expected a non-empty (N, D) array, got {X.shape}")
    N = len(X)
    if N == 1:
        return 0.0, True

    def distances_from(x):  # by blocks of rows, so that no float64 copy of X is made
        x = np.asarray(x, dtype=np.float64)
        return np.concatenate([np.linalg.norm(X[s:s + 8192] - x, axis=1) for s in range(0, N, 8192)])

    if N <= exact_limit:
        X64 = X.astype(np.float64)
        sq = np.einsum("ij,ij->i", X64, X64)
        best, pair = -1.0, (0, 0)
        for start in range(0, N, block):
            rows = X64[start:start + block]
            d2 = sq[start:start + block, None] + sq[None, :] - 2.0 * (rows @ X64.T)
            i, j = np.unravel_index(int(np.argmax(d2)), d2.shape)
            if d2[i, j] > best:
                best, pair = float(d2[i, j]), (start + int(i), int(j))
        return float(np.linalg.norm(X64[pair[0]] - X64[pair[1]])), True
    mean = X.mean(axis=0, dtype=np.float64)
    best = 0.0
    for i in np.argsort(-distances_from(mean), kind="stable")[:starts]:
        reach = -1.0
        while True:
            d = distances_from(X[int(i)])
            j = int(np.argmax(d))
            if d[j] <= reach:
                break
            reach, i = float(d[j]), j
        best = max(best, reach)
    return best, False


def chordal_mean_rotation(R: np.ndarray) -> np.ndarray:
    """The rotation matrix nearest (Frobenius) the mean of the (N, 3, 3) rotation matrices R."""
    M = np.asarray(R, dtype=np.float64).mean(axis=0)
    U, _, Vt = np.linalg.svd(M)
    return U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt


def as_poses(X_WE: np.ndarray | RigidTransform, what: str) -> np.ndarray:
    """(N, 4, 4) float64 from homogeneous matrices or objects with GetAsMatrix4 (RigidTransform)."""
    if hasattr(X_WE, "GetAsMatrix4"):
        X_WE = X_WE.GetAsMatrix4()
    X = np.asarray(X_WE, dtype=np.float64)
    if X.shape == (4, 4):
        X = X[None]
    if X.ndim != 3 or X.shape[1:] != (4, 4) or not np.isfinite(X).all():
        raise ValueError(f"{what}: expected finite (N, 4, 4) homogeneous poses, got shape {X.shape}")
    return X


def tilt_vectors(R: np.ndarray) -> np.ndarray:
    """(N, 3) rotation vectors of the shortest rotations taking z to the z axes of the (N, 3, 3)
    rotation matrices R (their twist about z left out); the angle is in [0, pi)."""
    z = np.asarray(R, dtype=np.float64)[:, :, 2]
    sin = np.hypot(z[:, 0], z[:, 1])  # the length of e_z x z = (-z_y, z_x, 0)
    angle = np.arctan2(sin, z[:, 2])
    scale = np.divide(angle, sin, out=np.ones_like(sin), where=sin > 1e-12)
    out = np.zeros((len(z), 3))
    np.multiply(-z[:, 1], scale, out=out[:, 0])
    np.multiply(z[:, 0], scale, out=out[:, 1])
    return out


def pose_features(X_WE: np.ndarray | RigidTransform, R_ref: np.ndarray) -> np.ndarray:
    """(N, 6): [p_WE, tilt vector of R_ref^T R_WE] (before the scaling by s_p and s_r)."""
    X = as_poses(X_WE, "X_WE")
    R = np.asarray(R_ref, dtype=np.float64).T @ X[:, :3, :3]
    out = np.empty((len(X), POSE_SIZE))
    out[:, :3] = X[:, :3, 3]
    out[:, 3:] = tilt_vectors(R)
    return out


def weights_vector(weights: np.ndarray | Sequence[float] | dict[str, float]) -> np.ndarray:
    """The (tactile, audio, pose) weights as a (3,) array, from a sequence or a dict by input name
    (missing inputs weigh 0); ValueError unless finite, >= 0 and not all zero."""
    if isinstance(weights, dict):
        unknown = set(weights) - set(MODALITIES)
        if unknown:
            raise ValueError(f"weights: unknown inputs {sorted(unknown)}; expected {list(MODALITIES)}")
        weights = [weights.get(m, 0.0) for m in MODALITIES]
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != (3,) or not np.all(np.isfinite(w)) or np.any(w < 0) or not np.any(w > 0):
        raise ValueError(f"weights: expected three finite weights >= 0 (tactile, audio, pose), not all "
                         f"zero, got {weights!r}")
    return w
