"""The 6D delta-pose action convention, in one place.

An action is `[dx, dy, dz, droll, dpitch, dyaw]`: a translation in metres along the world axes and
a rotation given as roll-pitch-yaw angles in radians, applied about the end-effector's origin in
world axes:

    p_new = p + dp,    R_new = R(drpy) * R.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

ACTION_SIZE = 6


def ApplyDeltaPose(X_WE: RigidTransform, action: np.ndarray) -> RigidTransform:
    """Returns X_WE moved by `action` (see the module docstring)."""
    a = np.asarray(action, dtype=float)
    if a.shape != (ACTION_SIZE,) or not np.all(np.isfinite(a)):
        raise ValueError(f"action must be 6 finite numbers [dx dy dz droll dpitch dyaw], got {action!r}")
    R = RotationMatrix(RollPitchYaw(a[3:])) @ X_WE.rotation()
    return RigidTransform(R, X_WE.translation() + a[:3])


def DeltaPoseBetween(X_WE_from: RigidTransform, X_WE_to: RigidTransform) -> np.ndarray:
    """The action that takes `X_WE_from` to `X_WE_to`: ApplyDeltaPose(from, a) == to."""
    R_delta = X_WE_to.rotation() @ X_WE_from.rotation().inverse()
    dp = X_WE_to.translation() - X_WE_from.translation()
    return np.concatenate([dp, RollPitchYaw(R_delta).vector()])


def ClampDeltaPose(action: np.ndarray, max_translation: float, max_rotation: float) -> np.ndarray:
    """Scales the translation and the rotation parts of `action` down to the given norms."""
    a = np.array(action, dtype=float)
    for part, limit in ((slice(0, 3), max_translation), (slice(3, 6), max_rotation)):
        norm = np.linalg.norm(a[part])
        if norm > limit:
            a[part] *= limit / norm
    return a


def PoseToVector(X: RigidTransform) -> np.ndarray:
    """[x, y, z, qw, qx, qy, qz]: a pose as a 7-vector, for Drake discrete state."""
    return np.concatenate([X.translation(), X.rotation().ToQuaternion().wxyz()])


def VectorToPose(x: np.ndarray) -> RigidTransform:
    """Inverse of PoseToVector; the quaternion is normalized."""
    q = np.asarray(x[3:7], dtype=float)
    return RigidTransform(RotationMatrix(Quaternion(q / np.linalg.norm(q))), np.asarray(x[:3]))
