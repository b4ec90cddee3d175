"""Where a held peg's bottom is, as a person imagines it from their fingertip pose: the peg assumed
where it was grasped, its bottom centre `offset` m along the fingertip frame E's z, radius `radius`.
Poses are in the (seen) hole frame F, whose z points out of the hole."""

from __future__ import annotations

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RigidTransform, RotationMatrix

_UP = np.array([0.0, 0.0, 1.0])


def _down_the_tilt(z: np.ndarray, radius: float) -> np.ndarray:
    """From the bottom centre to the lowest point of the bottom rim, for the peg axis `z`."""
    w = -(_UP - z[2] * z)
    n = np.linalg.norm(w)
    return radius * w / n if n > 1e-9 else np.zeros(3)


def lowest_rim_point(X_FE: RigidTransform, *, offset: float, radius: float) -> np.ndarray:
    """The lowest point of the peg's bottom rim, in F."""
    z = X_FE.rotation().col(2)
    return X_FE.translation() + offset * z + _down_the_tilt(z, radius)


def fingertip_for_point(R_FE: RotationMatrix, p_FL: np.ndarray, *, offset: float, radius: float,
                        lowest: bool) -> np.ndarray:
    """E's position (F) that puts the lowest rim point (`lowest`) or the bottom centre at p_FL."""
    z = R_FE.col(2)
    return p_FL - offset * z - (_down_the_tilt(z, radius) if lowest else 0.0)


def step_towards(p: np.ndarray, q_wxyz: np.ndarray, p_target: np.ndarray, R_target: RotationMatrix,
                 speed: float, angular_speed: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """One step of at most `speed * dt` m and `angular_speed * dt` rad from (p, q) to the target.
    Returns (position, quaternion wxyz)."""
    dp = p_target - p
    n = np.linalg.norm(dp)
    p_new = p_target if n <= speed * dt else p + dp * (speed * dt / n)
    q_now = Quaternion(q_wxyz / np.linalg.norm(q_wxyz))
    q_target = R_target.ToQuaternion()
    angle = RotationMatrix(q_now).InvertAndCompose(RotationMatrix(q_target)).ToAngleAxis().angle()
    fraction = 1.0 if angle <= angular_speed * dt else angular_speed * dt / angle
    return p_new, q_now.slerp(fraction, q_target).wxyz()
