"""Hand-eye calibration: the camera frame C of the data-collection rig in the robot base frame R.

The paper's procedure (appendix "Calibration and Filtering of Fingertip Poses"): the object is gripped
at six equidistant positions between a start and an end point that are replicated in both setups, once
by the human hand (its pose seen by the camera through the ArUco marker: X_CH_i, hand frame H in the
camera frame) and once by the robot (its forward kinematics: X_RE_i, end-effector frame E in the robot
base frame). OpenCV's `calibrateHandEye` then relates the two frames.

Convention
----------
We want X_RC: the pose of the camera frame in the robot base frame, i.e. the transform that maps
camera-frame coordinates to robot-frame coordinates, p_R = X_RC p_C. (`Trajectory.calibration` stores
this matrix; fingertip poses become X_RF = X_RC X_CF.)

Because the object is held at the same physical place in both setups, the hand frame and the
end-effector frame differ by a constant grip offset X_EH (identity if they coincide):

    X_RE_i X_EH = X_RC X_CH_i      for every i.

`cv2.calibrateHandEye` solves the eye-in-hand problem  G_i X T_i = const  for X = "cam2gripper",
given G_i = "gripper2base" and T_i = "target2cam" (each named "a2b" maps frame-a coordinates to
frame-b coordinates). Rewriting ours as  X_ER_i X_RC X_CH_i = X_EH = const  shows the roles:

    gripper2base := X_ER_i = inverse(X_RE_i)   ("gripper" = robot base R, "base" = end-effector E)
    target2cam   := X_CH_i                      ("target" = hand H, "cam" = camera C)
    cam2gripper  =  X_RC                        (what we want)

so the robot poses are passed inverted and the camera poses as they are, and the unknown grip offset
X_EH never has to be known. AX = XB needs rotation between the poses about at least two different
axes; six poses that only translate leave the rotation of X_RC undetermined, and this module raises
instead of returning a meaningless answer. `refine=True` (the default) follows OpenCV's linear
solution with a least-squares refinement of X_RC and X_EH together on all pose residuals.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
import scipy.optimize
from scipy.spatial.transform import Rotation

METHODS = {"tsai": cv2.CALIB_HAND_EYE_TSAI, "park": cv2.CALIB_HAND_EYE_PARK,
           "horaud": cv2.CALIB_HAND_EYE_HORAUD, "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
           "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS}


class CalibrationError(ValueError):
    """Calibration poses that are malformed or cannot determine the transform."""


def make_transform(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    X = np.eye(4)
    X[:3, :3] = R
    X[:3, 3] = p
    return X


def invert_transform(X: np.ndarray) -> np.ndarray:
    R, p = X[:3, :3], X[:3, 3]
    return make_transform(R.T, -R.T @ p)


def _check_pose_list(poses, name: str) -> np.ndarray:
    poses = np.asarray(poses, dtype=float)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise CalibrationError(f"{name}: expected (n, 4, 4) homogeneous transforms, got {poses.shape}")
    if not np.all(np.isfinite(poses)):
        raise CalibrationError(f"{name}: contains NaN or infinity")
    R = poses[:, :3, :3]
    if np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max() > 1e-6 \
            or np.abs(np.linalg.det(R) - 1).max() > 1e-6:
        raise CalibrationError(f"{name}: rotations must be orthonormal with determinant +1")
    return poses


def _rotation_spread_deg(poses: np.ndarray) -> float:
    """The largest angle between the rotation axes of relative motions, a measure of how well AX = XB
    is conditioned (0 when all relative rotations share one axis or there is no rotation)."""
    axes = []
    for i in range(1, len(poses)):
        r = Rotation.from_matrix(poses[i, :3, :3] @ poses[0, :3, :3].T).as_rotvec()
        if np.linalg.norm(r) > np.deg2rad(1.0):
            axes.append(r / np.linalg.norm(r))
    best = 0.0
    for i in range(len(axes)):
        for j in range(i + 1, len(axes)):
            c = abs(float(np.dot(axes[i], axes[j])))
            best = max(best, np.rad2deg(np.arccos(min(1.0, c))))
    return best


def hand_eye_calibration(robot_poses: np.ndarray, camera_poses: np.ndarray, *,
                         method: str = "daniilidis", refine: bool = True,
                         X_EH: np.ndarray | None = None) -> np.ndarray:
    """X_RC (4x4): the camera frame in the robot base frame, from paired poses (module docstring).

    robot_poses: (n,4,4) X_RE_i, the end-effector in the robot base frame (forward kinematics).
    camera_poses: (n,4,4) X_CH_i, the hand (marker or fingertip frame) in the camera frame.
    n >= 3 with rotation about at least two different axes; the paper uses six.
    X_EH: the grip offset (hand frame in the end-effector frame) when it is known, e.g. identity when
    hand and robot hold the object at the same point; the refinement then keeps it fixed, which
    constrains the translation of X_RC much better. None (default): estimated with X_RC."""
    A = _check_pose_list(robot_poses, "robot_poses")
    B = _check_pose_list(camera_poses, "camera_poses")
    if len(A) != len(B):
        raise CalibrationError(f"camera_poses: expected {len(A)} poses to pair with robot_poses, "
                               f"got {len(B)}")
    if len(A) < 3:
        raise CalibrationError(f"robot_poses: need at least 3 pose pairs (the paper uses 6), got {len(A)}")
    if method not in METHODS:
        raise CalibrationError(f"method: expected one of {sorted(METHODS)}, got {method!r}")
    spread = _rotation_spread_deg(A)
    if spread < 5.0:
        raise CalibrationError(
            f"robot_poses: the relative rotations between the poses share one axis (or are under "
            f"1 degree; largest angle between axes {spread:.1f} degrees); hand-eye calibration needs "
            "the object gripped in orientations that differ about at least two axes")
    G = [invert_transform(X) for X in A]
    R, t = cv2.calibrateHandEye([g[:3, :3] for g in G], [g[:3, 3].reshape(3, 1) for g in G],
                                [b[:3, :3] for b in B], [b[:3, 3].reshape(3, 1) for b in B],
                                method=METHODS[method])
    X = make_transform(R, np.asarray(t).ravel())
    if refine:
        X = _refine(A, B, X, X_EH=None if X_EH is None else np.asarray(X_EH, dtype=float))
    return X


def grip_offset(robot_poses: np.ndarray, camera_poses: np.ndarray, X_RC: np.ndarray) -> np.ndarray:
    """X_EH: the hand frame in the end-effector frame implied by X_RC (mean over the pairs)."""
    A = _check_pose_list(robot_poses, "robot_poses")
    B = _check_pose_list(camera_poses, "camera_poses")
    offsets = np.array([invert_transform(a) @ X_RC @ b for a, b in zip(A, B)])
    R = Rotation.from_matrix(offsets[:, :3, :3]).mean().as_matrix()
    return make_transform(R, offsets[:, :3, 3].mean(axis=0))


def _refine(A, B, X0, position_scale=1e-3, rotation_scale=np.deg2rad(0.5), X_EH=None) -> np.ndarray:
    """Least squares over (X_RC, X_EH), or X_RC alone when X_EH is given: residuals of X_CH_i against
    X_RC^-1 X_RE_i X_EH, positions in mm and rotations in half-degrees so both count alike."""

    def unpack(q):
        X = make_transform(Rotation.from_rotvec(q[:3]).as_matrix(), q[3:6])
        if X_EH is not None:
            return X, X_EH
        return X, make_transform(Rotation.from_rotvec(q[6:9]).as_matrix(), q[9:12])

    def residuals(q):
        X, Y = unpack(q)
        Xi = invert_transform(X)
        r = []
        for a, b in zip(A, B):
            P = Xi @ a @ Y
            r.append((P[:3, 3] - b[:3, 3]) / position_scale)
            r.append(Rotation.from_matrix(P[:3, :3] @ b[:3, :3].T).as_rotvec() / rotation_scale)
        return np.concatenate(r)

    q0 = np.concatenate([Rotation.from_matrix(X0[:3, :3]).as_rotvec(), X0[:3, 3]])
    if X_EH is None:
        Y0 = grip_offset(A, B, X0)
        q0 = np.concatenate([q0, Rotation.from_matrix(Y0[:3, :3]).as_rotvec(), Y0[:3, 3]])
    solution = scipy.optimize.least_squares(residuals, q0, method="lm")
    if not solution.success:
        return X0
    return unpack(solution.x)[0]


def simulate_calibration_poses(X_true: np.ndarray, n: int = 6,
                               rng: np.random.Generator | int | None = None,
                               position_noise: float = 0.3e-3, rotation_noise_deg: float = 0.1, *,
                               start: Sequence[float] = (0.45, -0.15, 0.25),
                               end: Sequence[float] = (0.45, 0.15, 0.05),
                               X_EH: np.ndarray | None = None,
                               orientation_spread_deg: float = 40.0
                               ) -> tuple[np.ndarray, np.ndarray]:
    """Simulates the paper's calibration: the object gripped at `n` equidistant positions on the line
    from `start` to `end` (robot frame, m), each grip in its own orientation (a random rotation of up
    to about `orientation_spread_deg` away from pointing down, as a hand holds it), seen by the robot
    (X_RE_i, exact forward kinematics) and by the camera (X_CH_i = X_true^-1 X_RE_i X_EH, then noise:
    Gaussian `position_noise` m per axis and a rotation of Gaussian `rotation_noise_deg` per axis).

    The default noise is that of a static hold averaged over many 60 Hz frames of a close ArUco marker.
    Returns (robot_poses (n,4,4), camera_poses (n,4,4))."""
    rng = np.random.default_rng(rng)
    X_true = np.asarray(X_true, dtype=float)
    X_EH = np.eye(4) if X_EH is None else np.asarray(X_EH, dtype=float)
    start, end = np.asarray(start, float), np.asarray(end, float)
    down = Rotation.from_euler("x", np.pi)  # gripper z axis pointing down
    X_C_R = invert_transform(X_true)
    robot, camera = [], []
    for i in range(n):
        s = i / (n - 1) if n > 1 else 0.0
        p = start + s * (end - start)
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = np.deg2rad(orientation_spread_deg) * rng.uniform(0.5, 1.0)
        R = (Rotation.from_rotvec(axis * angle) * down).as_matrix()
        X_RE = make_transform(R, p)
        X_CH = X_C_R @ X_RE @ X_EH
        noisy = X_CH.copy()
        noisy[:3, 3] += rng.normal(scale=position_noise, size=3)
        dR = Rotation.from_rotvec(rng.normal(scale=np.deg2rad(rotation_noise_deg), size=3))
        noisy[:3, :3] = dR.as_matrix() @ X_CH[:3, :3]
        robot.append(X_RE)
        camera.append(noisy)
    return np.array(robot), np.array(camera)


def transform_error(X_estimate: np.ndarray, X_true: np.ndarray) -> tuple[float, float]:
    """(translation error in m, rotation error in degrees) between two transforms."""
    E = invert_transform(np.asarray(X_true)) @ np.asarray(X_estimate)
    return (float(np.linalg.norm(np.asarray(X_estimate)[:3, 3] - np.asarray(X_true)[:3, 3])),
            float(np.rad2deg(Rotation.from_matrix(E[:3, :3]).magnitude())))
