"""Cleaning tracked fingertip poses: IQR outliers, a median filter, and a zero-phase low-pass.

From the paper's appendix ("Calibration and Filtering of Fingertip Poses"): outliers are found on the
delta transformations between consecutive poses (delta translations and delta Euler angles) with the
interquartile-range rule, replaced using a median filter of window 3, and a low-pass filter then
removes high-frequency noise (5 Hz sampling, 2 Hz cutoff in the paper).

Delta convention (the same as the actions, `mimictouch_drake.actions`): between poses i and i+1,
    d_p[i]   = p[i+1] - p[i]                         (world axes)
    d_rpy[i] = RollPitchYaw(R[i+1] R[i]^T)           (Drake's roll-pitch-yaw, about world axes)
so that p[i+1] = p[i] + d_p[i] and R[i+1] = R(d_rpy[i]) R[i].
"""

from __future__ import annotations

import math

import numpy as np
import scipy.signal
from scipy.spatial.transform import Rotation

# Drake's RollPitchYaw(r, p, y) is R = Rz(y) Ry(p) Rx(r): scipy's extrinsic "xyz".
_RPY = "xyz"


class FilteringError(ValueError):
    """Poses or filter settings that cannot be filtered as asked."""


def iqr_outliers(x: np.ndarray, k: float = 1.5) -> np.ndarray:
    """Outlier mask of the interquartile-range rule, per column.

    A value is an outlier when it lies below Q1 - k IQR or above Q3 + k IQR of its column
    (IQR = Q3 - Q1; quartiles by numpy's default linear interpolation). Returns a bool array of x's
    shape (1-D input gives a 1-D mask)."""
    x = np.asarray(x, dtype=float)
    if x.ndim not in (1, 2):
        raise FilteringError(f"iqr_outliers: expected a 1-D or 2-D array, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise FilteringError("iqr_outliers: values contain NaN or infinity")
    if len(x) == 0:
        return np.zeros(x.shape, bool)
    q1, q3 = np.percentile(x, [25.0, 75.0], axis=0)
    iqr = q3 - q1
    return (x < q1 - k * iqr) | (x > q3 + k * iqr)


def _check_poses(poses, name="poses") -> np.ndarray:
    poses = np.asarray(poses, dtype=float)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise FilteringError(f"{name}: expected (N, 4, 4) homogeneous transforms, got {poses.shape}")
    if not np.all(np.isfinite(poses)):
        raise FilteringError(f"{name}: contains NaN or infinity")
    return poses


def pose_deltas(poses: np.ndarray) -> np.ndarray:
    """(N-1, 6): [d_p, d_rpy] between consecutive poses (module docstring)."""
    poses = _check_poses(poses)
    dp = poses[1:, :3, 3] - poses[:-1, :3, 3]
    R = poses[:, :3, :3]
    dR = R[1:] @ np.swapaxes(R[:-1], 1, 2)
    drpy = Rotation.from_matrix(dR).as_euler(_RPY) if len(dR) else np.zeros((0, 3))
    return np.hstack([dp, drpy])


def median3(x: np.ndarray) -> np.ndarray:
    """Median filter of window 3 along axis 0. The ends are mirrored, so the first row is
    median(x1, x0, x1) = x1 (an outlier at an end takes its neighbour's value; scipy.signal.medfilt
    would pad with zeros instead)."""
    x = np.asarray(x, dtype=float)
    if len(x) < 3:
        return x.copy()
    padded = np.concatenate([x[1:2], x, x[-2:-1]])
    return np.median(np.stack([padded[:-2], padded[1:-1], padded[2:]]), axis=0)


def remove_pose_outliers(poses: np.ndarray, k: float = 1.5) -> np.ndarray:
    """Finds outliers on the deltas between consecutive poses and replaces them with a window-3
    median of the poses.

    1. deltas = `pose_deltas(poses)` (N-1, 6); outliers = `iqr_outliers(deltas, k)`, per column.
    2. An outlier in row i (the delta from pose i to pose i+1) marks poses i and i+1 for that column.
    3. Each marked pose takes the window-3 median (`median3`, over poses j-1, j, j+1 of the original
       input) of what its column describes:
       - translation column a (dx, dy or dz): the position along world axis a;
       - any rotation column (droll, dpitch or dyaw): all three components of the rotation vector
         r_j = log(R_ref^T R_j), R_ref the mean rotation, then R_j = R_ref exp(median r) (a rotation).
       Nothing is integrated, so a replaced value never shifts the poses after it: a spike (one pose
       off, i.e. a delta out and a delta back) takes its neighbours' value, a lasting step is kept as a
       step (a median keeps steps), and poses not marked are returned exactly as given. Where nothing
       is an outlier the output equals the input (a copy).
    """
    poses = _check_poses(poses)
    out = poses.copy()
    if len(poses) < 4:
        return out
    mask = iqr_outliers(pose_deltas(poses), k)
    if not mask.any():
        return out
    marked = np.zeros((len(poses), 6), bool)
    marked[:-1] |= mask
    marked[1:] |= mask
    for axis in range(3):
        rows = marked[:, axis]
        if rows.any():
            out[rows, axis, 3] = median3(poses[:, axis, 3])[rows]
    rows = marked[:, 3:].any(axis=1)
    if rows.any():
        R_ref = mean_rotation(poses[:, :3, :3])
        r = Rotation.from_matrix(R_ref.T @ poses[:, :3, :3]).as_rotvec()
        out[rows, :3, :3] = R_ref @ Rotation.from_rotvec(median3(r)[rows]).as_matrix()
    return out


def lowpass(x: np.ndarray, rate_hz: float, cutoff_hz: float, order: int = 4) -> np.ndarray:
    """Zero-phase Butterworth low-pass along axis 0 (scipy.signal.butter + filtfilt, run forwards and
    backwards, so the effective order is 2 * `order` and there is no delay). The ends are padded by
    odd extension (filtfilt's default) over three cutoff periods, or the whole signal if shorter.

    `x` needs more than 3 * (order + 1) samples (filtfilt's edge padding); cutoff must be below the
    Nyquist frequency rate_hz / 2."""
    x = np.asarray(x, dtype=float)
    if not rate_hz > 0:
        raise FilteringError(f"lowpass: rate_hz must be > 0, got {rate_hz}")
    if not 0 < cutoff_hz < rate_hz / 2:
        raise FilteringError(f"lowpass: cutoff_hz must be in (0, {rate_hz / 2}) (below Nyquist for "
                             f"{rate_hz} Hz), got {cutoff_hz}")
    b, a = scipy.signal.butter(order, cutoff_hz, btype="low", fs=rate_hz)
    minimum = 3 * max(len(a), len(b))
    if len(x) <= minimum:
        raise FilteringError(f"lowpass: needs more than {minimum} samples for an order-{order} filter, "
                             f"got {len(x)}")
    # Odd extension at both ends, three cutoff periods long where the data allow, so the filter's
    # start-up transient has died out before the first real sample.
    padlen = min(len(x) - 1, max(minimum, int(math.ceil(3 * rate_hz / cutoff_hz))))
    return scipy.signal.filtfilt(b, a, x, axis=0, padlen=padlen)


def mean_rotation(R: np.ndarray) -> np.ndarray:
    """The chordal L2 mean of rotation matrices (scipy Rotation.mean)."""
    return Rotation.from_matrix(R).mean().as_matrix()


def lowpass_poses(poses: np.ndarray, rate_hz: float, cutoff_hz: float,
                  order: int = 4) -> np.ndarray:
    """Low-pass filters positions directly and rotations on SO(3).

    Rotations: with R_ref the mean rotation, r_i = log(R_ref^T R_i) (rotation vectors in the
    reference's frame) are low-passed and mapped back as R_ref exp(r_i'), which is always a rotation.
    The rotation vectors are continuous as long as every R_i is within 170 degrees of R_ref; beyond
    that the error says so instead of filtering across the wrap at 180 degrees."""
    poses = _check_poses(poses)
    out = np.zeros_like(poses)
    out[:, 3, 3] = 1.0
    out[:, :3, 3] = lowpass(poses[:, :3, 3], rate_hz, cutoff_hz, order)
    R_ref = mean_rotation(poses[:, :3, :3])
    r = Rotation.from_matrix(R_ref.T @ poses[:, :3, :3]).as_rotvec()
    angle = np.linalg.norm(r, axis=1)
    if angle.max() > np.deg2rad(170.0):
        raise FilteringError(f"lowpass_poses: pose {int(np.argmax(angle))} is "
                             f"{np.rad2deg(angle.max()):.1f} degrees from the mean rotation; "
                             "expected less than 170 to filter rotation vectors")
    out[:, :3, :3] = R_ref @ Rotation.from_rotvec(lowpass(r, rate_hz, cutoff_hz, order)).as_matrix()
    return out


def filter_poses(poses: np.ndarray, rate_hz: float, cutoff_hz: float = 2.0, *, k: float = 1.5,
                 order: int = 4) -> np.ndarray:
    """`remove_pose_outliers` then `lowpass_poses` (the paper's order)."""
    return lowpass_poses(remove_pose_outliers(poses, k), rate_hz, cutoff_hz, order)
