"""Hand-eye calibration, pose filtering and stream alignment on data whose truth is known."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mimictouch_drake.data.raw_streams import RawStreams
from mimictouch_drake.demos.alignment import AlignmentError, align_streams, make_trajectory
from mimictouch_drake.demos.calibration import (CalibrationError, grip_offset, hand_eye_calibration,
                                                make_transform, simulate_calibration_poses,
                                                transform_error)
from mimictouch_drake.demos.filtering import (filter_poses, iqr_outliers, lowpass, lowpass_poses,
                                              remove_pose_outliers)

X_TRUE = make_transform(Rotation.from_euler("xyz", [-150, 8, 35], degrees=True).as_matrix(),
                        [0.75, -0.2, 0.65])


# ------------------------------------------------------------------------------------ calibration

def test_noiseless_pairs_give_the_camera_to_robot_transform():
    robot, camera = simulate_calibration_poses(X_TRUE, 6, rng=3, position_noise=0,
                                               rotation_noise_deg=0)
    X = hand_eye_calibration(robot, camera, refine=False)  # OpenCV's answer alone
    assert np.allclose(X, X_TRUE, atol=1e-9)
    # The convention: X maps camera coordinates to robot coordinates.
    p_C = camera[2][:3, 3]
    assert np.allclose(X[:3, :3] @ p_C + X[:3, 3], robot[2][:3, 3], atol=1e-9)


@pytest.mark.parametrize("seed", range(8))
def test_six_noisy_pairs_recover_it_within_2mm_1deg(seed):
    robot, camera = simulate_calibration_poses(X_TRUE, 6, rng=seed)
    dp, dr = transform_error(hand_eye_calibration(robot, camera, X_EH=np.eye(4)), X_TRUE)
    assert dp < 2e-3 and dr < 1.0


def test_unknown_grip_offset_is_estimated_too():
    X_EH = make_transform(Rotation.from_euler("z", 12, degrees=True).as_matrix(), [0.0, 0.01, 0.03])
    robot, camera = simulate_calibration_poses(X_TRUE, 6, rng=11, X_EH=X_EH)
    X = hand_eye_calibration(robot, camera)
    dp, dr = transform_error(X, X_TRUE)
    assert dp < 5e-3 and dr < 1.0
    assert transform_error(grip_offset(robot, camera, X), X_EH)[0] < 5e-3
    # Pretending the offset is identity must do worse than estimating it.
    assert transform_error(hand_eye_calibration(robot, camera, X_EH=np.eye(4)), X_TRUE)[0] > 5e-3


def test_pure_translation_is_refused():
    robot, camera = simulate_calibration_poses(X_TRUE, 6, rng=0, orientation_spread_deg=0.0)
    robot[:, :3, :3] = robot[0, :3, :3]
    with pytest.raises(CalibrationError, match="robot_poses: .*two axes"):
        hand_eye_calibration(robot, camera)
    with pytest.raises(CalibrationError, match="camera_poses: expected 6"):
        hand_eye_calibration(robot, camera[:5])


# -------------------------------------------------------------------------------------- filtering

def smooth_poses(n=120, rate=60.0):
    """Speed ramping up linearly, so every delta column is spread uniformly: nothing is an IQR
    outlier."""
    t = np.arange(n) / rate
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, :3, 3] = np.stack([0.05 * t ** 2, -0.03 * t ** 2 + 0.01 * t, 0.2 - 0.02 * t ** 2], axis=1)
    poses[:, :3, :3] = Rotation.from_rotvec(np.outer((t / t[-1]) ** 2, [0.1, -0.2, 0.3])).as_matrix()
    return poses


def test_iqr_rule_per_column():
    x = np.column_stack([np.arange(20.0), np.arange(20.0)])
    x[5, 1] = 100.0
    x[7, 0] = -50.0
    mask = iqr_outliers(x)
    assert mask.shape == x.shape
    assert np.flatnonzero(mask[:, 0]).tolist() == [7] and np.flatnonzero(mask[:, 1]).tolist() == [5]
    assert not iqr_outliers(x, k=1000.0).any()


def test_clean_poses_are_unchanged():
    poses = smooth_poses()
    out = remove_pose_outliers(poses)
    assert np.array_equal(out, poses)


def test_injected_outliers_are_removed():
    clean = smooth_poses()
    noisy = clean.copy()
    noisy[30, 0, 3] += 0.02  # a 2 cm jump of the tracked marker in one frame
    noisy[70, :3, :3] = Rotation.from_euler("y", 15, degrees=True).as_matrix() @ noisy[70, :3, :3]
    out = remove_pose_outliers(noisy)

    def angle(R1, R2):
        return Rotation.from_matrix(R1[:3, :3] @ R2[:3, :3].T).magnitude()

    # The spike takes its neighbours' value: off the truth by at most about one step.
    assert abs(out[30, 0, 3] - clean[30, 0, 3]) <= abs(clean[31, 0, 3] - clean[30, 0, 3]) + 1e-12
    assert angle(out[70], clean[70]) <= 1.5 * angle(clean[71], clean[70])
    assert angle(out[70], clean[70]) < np.deg2rad(1.0) < np.deg2rad(15) - 1e-3
    untouched = np.ones(len(clean), bool)
    untouched[[29, 30, 31, 69, 70, 71]] = False
    assert np.array_equal(out[untouched], noisy[untouched])  # nothing integrated, nothing drifts
    R = out[:, :3, :3]
    assert np.allclose(np.swapaxes(R, 1, 2) @ R, np.eye(3), atol=1e-12)


def test_lowpass_attenuates_above_cutoff_and_passes_below():
    rate, cutoff = 5.0, 2.0  # the paper's
    t = np.arange(400) / rate
    low = np.sin(2 * np.pi * 0.2 * t)
    high = np.sin(2 * np.pi * 2.4 * t)
    middle = slice(50, -50)
    assert np.max(np.abs(lowpass(high, rate, cutoff)[middle])) < 0.1
    assert np.allclose(lowpass(low, rate, cutoff)[middle], low[middle], atol=0.05)
    with pytest.raises(ValueError, match="cutoff_hz"):
        lowpass(low, rate, 3.0)  # above Nyquist


def test_pose_filter_smooths_noise_and_stays_on_so3():
    rng = np.random.default_rng(0)
    clean = smooth_poses(300)
    noisy = clean.copy()
    noisy[:, :3, 3] += rng.normal(scale=1e-3, size=(300, 3))
    noisy[:, :3, :3] = Rotation.from_rotvec(rng.normal(scale=np.deg2rad(1), size=(300, 3))).as_matrix() \
        @ noisy[:, :3, :3]
    out = filter_poses(noisy, 60.0, 2.0)
    R = out[:, :3, :3]
    assert np.allclose(np.swapaxes(R, 1, 2) @ R, np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(R), 1.0)

    def errors(X):
        dp = np.linalg.norm(X[:, :3, 3] - clean[:, :3, 3], axis=1)
        dr = Rotation.from_matrix(X[:, :3, :3] @ np.swapaxes(clean[:, :3, :3], 1, 2)).magnitude()
        return np.sqrt(np.mean(dp[20:-20] ** 2)), np.sqrt(np.mean(dr[20:-20] ** 2))

    (p0, r0), (p1, r1) = errors(noisy), errors(out)
    assert p1 < p0 / 3 and r1 < r0 / 3
    # Constant velocity about a fixed axis is (up to the ends) what the filter leaves alone.
    t = np.arange(300) / 60.0
    steady = np.tile(np.eye(4), (300, 1, 1))
    steady[:, :3, 3] = np.outer(t, [0.01, -0.02, 0.005])
    steady[:, :3, :3] = Rotation.from_rotvec(np.outer(t - 2.5, [0.0, 0.1, 0.05])).as_matrix()
    assert np.allclose(lowpass_poses(steady, 60.0, 2.0)[30:-30], steady[30:-30], atol=1e-6)


# -------------------------------------------------------------------------------------- alignment

FS = 44100.0


def timestamp_streams(pose_start=0.013, tactile_start=0.021, audio_start=-0.31, duration=2.0):
    """Streams whose values encode their own timestamps: pose x = t, tactile pixel = frame index
    (times known), audio sample = its time."""
    pose_times = pose_start + np.arange(int(duration * 60)) / 60.0
    poses = np.tile(np.eye(4), (len(pose_times), 1, 1))
    poses[:, 0, 3] = pose_times
    poses[:, :3, :3] = Rotation.from_rotvec(np.outer(pose_times, [0, 0, 0.5])).as_matrix()
    tactile_times = tactile_start + np.arange(int(duration * 15)) / 15.0 + 0.003 * np.sin(
        np.arange(int(duration * 15)))  # a little jitter
    images = np.zeros((len(tactile_times), 2, 3, 3), np.uint8)
    images[:, 0, 0, 0] = np.arange(len(tactile_times))
    n = int((duration + 0.5) * FS)
    audio = (audio_start + np.arange(n) / FS).astype(np.float64)
    raw = RawStreams(pose_times=pose_times, poses=poses, tactile_times=tactile_times,
                     tactile_images=images, audio=audio.astype(np.float32), audio_rate=FS,
                     audio_start_time=audio_start)
    return raw, audio


def test_alignment_grid_windows_and_no_future_data():
    raw, audio_times = timestamp_streams()
    a = align_streams(raw)
    t = a["time"]
    # First time all three exist: pose 0.013, tactile 0.021 (jitter 0 there), a full 0.5 s window
    # ends at -0.31 + 0.5 - 1/FS = 0.19 s; the first multiple of 1/15 at or after 0.19 is 3/15.
    assert t[0] == pytest.approx(3 / 15, abs=1e-12)
    # Last: pose stream ends at 0.013 + 119/60 = 1.9963; the last grid time at or before it is 29/15.
    assert t[-1] == pytest.approx(29 / 15, abs=1e-12) and len(t) == 27
    assert np.allclose(np.diff(t), 1 / 15, atol=1e-12, rtol=0)
    # Tactile: the latest frame at or before t, never a later one.
    frame_times = raw.tactile_times[a["tactile"][:, 0, 0, 0]]
    assert np.all(frame_times <= t + 1e-9)
    later = np.searchsorted(raw.tactile_times, t, side="right")
    assert np.all((later >= len(raw.tactile_times)) | (raw.tactile_times[np.minimum(later, len(raw.tactile_times) - 1)] > t))
    # Audio: 22050 samples ending at the latest sample at or before t: window = (t - 0.5, t].
    assert a["audio"].shape == (27, 22050)
    end_times = audio_times[a["audio_end_index"]]
    start_times = audio_times[a["audio_end_index"] - 22049]
    assert np.all(end_times <= t + 1e-9) and np.all(end_times > t - 1 / FS)
    assert np.all(start_times > t - 0.5) and np.all(start_times <= t - 0.5 + 1 / FS + 1e-9)
    assert np.allclose(a["audio"][:, -1], end_times, atol=1e-6)  # the window's values are its times
    # Pose: x encodes time, so interpolation puts it exactly at t; rotation is slerped.
    assert np.allclose(a["X_WE"][:, 0, 3], t, atol=1e-12)
    assert np.allclose(Rotation.from_matrix(a["X_WE"][:, :3, :3]).as_rotvec()[:, 2], 0.5 * t, atol=1e-9)


def test_alignment_start_and_end_limits_and_errors():
    raw, _ = timestamp_streams()
    a = align_streams(raw, start_time=0.5, end_time=1.0)
    assert a["time"][0] == pytest.approx(8 / 15) and a["time"][-1] == pytest.approx(1.0)
    late_audio, _ = timestamp_streams(audio_start=0.2)  # first full window ends at 0.7 - 1/FS
    assert align_streams(late_audio)["time"][0] == pytest.approx(11 / 15)
    raw.tactile_times = raw.tactile_times + 5.0
    with pytest.raises(AlignmentError, match="overlap"):
        align_streams(raw)
    raw, _ = timestamp_streams()
    raw.pose_times = raw.pose_times.copy()
    raw.pose_times[5] = raw.pose_times[4]
    with pytest.raises(ValueError, match="pose_times"):
        align_streams(raw)


def test_make_trajectory_actions_reach_the_next_pose():
    raw, _ = timestamp_streams()
    traj = make_trajectory(raw, source="human", outcome="success", scenario="s", seed=4,
                           calibration=np.eye(4))
    traj.validate()
    assert traj.serial.tolist() == list(range(len(traj)))
    assert np.all(traj.phase == -1)
    assert np.allclose(traj.action[:-1, 0], 1 / 15) and np.allclose(traj.action[:-1, 5], 0.5 / 15)
    assert np.all(traj.action[-1] == 0)
    with pytest.raises(ValueError, match="phases: expected one label per aligned sample"):
        make_trajectory(raw, source="human", outcome="success", scenario="s", seed=4,
                        calibration=np.eye(4), phases=np.zeros(3, np.int8))
