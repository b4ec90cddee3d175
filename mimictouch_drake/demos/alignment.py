"""Aligning the raw streams of one demonstration onto the 15 Hz policy grid.

The paper's appendix ("Sensor Data Alignment"): fingertip poses (60 Hz) are downsampled to 15 Hz,
tactile images arrive at 15 Hz, and the 44.1 kHz audio is cut into 0.5 s windows (22,050 samples)
of which a new one starts every 1/15 s, so consecutive windows overlap by about 0.43 s.

Sample times are multiples of 1/rate_hz, t_k = k / rate_hz (computed from the integer k, so the
spacing is exact up to rounding, never accumulated). At each t_k:

* pose: interpolated between the two pose measurements that bracket t_k (linear in position, slerp
  in rotation). It never extrapolates: t_k must lie within [pose_times[0], pose_times[-1]].
* tactile: the latest frame whose timestamp is at or before t_k (never a later frame).
* audio: the `audio_window_s` window ending at t_k: the samples j with
  t_k - audio_window_s < audio_start_time + j / audio_rate <= t_k, i.e. exactly
  round(audio_window_s * audio_rate) samples, the last of which is the latest at or before t_k.

The first sample is the first grid time at which all three are available (a pose at or before it, a
tactile frame at or before it, a full audio window ending at it); the last is the last grid time that
still has a pose after it to interpolate towards (or exactly on it), a full audio window, and a tactile
frame no older than one median frame interval (so a tactile stream that stops early is not repeated
as stale frames). Comparisons allow 1 ns of rounding (`TIME_TOLERANCE_S`). Nothing is resampled or
clipped: timestamps must be strictly increasing, otherwise the error names the stream.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy.spatial.transform import Rotation, Slerp

from mimictouch_drake.data.dataset import PHASES, Trajectory
from mimictouch_drake.data.raw_streams import RawStreams

TIME_TOLERANCE_S = 1e-9


class AlignmentError(ValueError):
    """The streams cannot be aligned (no overlap, bad timestamps, bad window size)."""


def audio_window_samples(audio_window_s: float, audio_rate: float) -> int:
    """The number of audio samples in a window; the window must hold a whole number of samples."""
    w = audio_window_s * audio_rate
    n = int(round(w))
    if n < 1 or abs(w - n) > 1e-6:
        raise AlignmentError(f"audio_window_s: {audio_window_s} s at {audio_rate} Hz is {w} samples; "
                             "expected a whole number >= 1")
    return n


def interpolate_poses(times: np.ndarray, poses: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Poses (4x4) at times `at`: linear position and slerp between the bracketing measurements.

    Every `at` must lie within [times[0], times[-1]] (1 ns of rounding allowed)."""
    at = np.asarray(at, dtype=float)
    tol = TIME_TOLERANCE_S
    if len(at) and (at.min() < times[0] - tol or at.max() > times[-1] + tol):
        raise AlignmentError(f"pose interpolation: times {at.min():.6f} .. {at.max():.6f} s outside the "
                             f"poses' {times[0]:.6f} .. {times[-1]:.6f} s (no extrapolation)")
    at = np.clip(at, times[0], times[-1])  # removes only the allowed rounding
    X = np.zeros((len(at), 4, 4))
    X[:, 3, 3] = 1.0
    if len(times) == 1:
        X[:] = poses[0]
        return X
    for axis in range(3):
        X[:, axis, 3] = np.interp(at, times, poses[:, axis, 3])
    X[:, :3, :3] = Slerp(times, Rotation.from_matrix(poses[:, :3, :3]))(at).as_matrix()
    return X


def _check_times(name: str, t: np.ndarray) -> None:
    if t.ndim != 1 or len(t) == 0:
        raise AlignmentError(f"raw.{name}: expected a non-empty 1-D array, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise AlignmentError(f"raw.{name}: contains NaN or infinite timestamps")
    if np.any(np.diff(t) <= 0):
        k = int(np.argmax(np.diff(t) <= 0))
        raise AlignmentError(f"raw.{name}: timestamps must be strictly increasing (index {k + 1}: "
                             f"{t[k + 1]} after {t[k]})")


def align_streams(raw: RawStreams, *, rate_hz: float = 15.0, audio_window_s: float = 0.5,
                  start_time: float | None = None, end_time: float | None = None) -> dict:
    """Aligns `raw` to the 1/rate_hz grid (see the module docstring).

    Returns a dict of arrays, one row per sample: `time` (T,), `X_WE` (T,4,4), `tactile` (T,H,W,3)
    uint8, `audio` (T,W) float32, and for traceability `tactile_index` (T,) (the raw frame used) and
    `audio_end_index` (T,) (the raw audio sample each window ends with). `start_time`/`end_time`
    narrow the span further; they never extend it past what the streams cover."""
    if not rate_hz > 0:
        raise AlignmentError(f"rate_hz: must be > 0, got {rate_hz}")
    pose_times = np.asarray(raw.pose_times, dtype=float)
    tactile_times = np.asarray(raw.tactile_times, dtype=float)
    _check_times("pose_times", pose_times)
    _check_times("tactile_times", tactile_times)
    raw.validate("raw")
    fs = float(raw.audio_rate)
    W = audio_window_samples(audio_window_s, fs)
    S = len(raw.audio)
    if S < W:
        raise AlignmentError(f"raw.audio: {S} samples is less than one {audio_window_s} s window ({W})")
    t0_audio = float(raw.audio_start_time)
    tol = TIME_TOLERANCE_S

    first = max(pose_times[0], tactile_times[0], t0_audio + (W - 1) / fs)
    frame_interval = float(np.median(np.diff(tactile_times))) if len(tactile_times) > 1 else 0.0
    last = min(pose_times[-1], t0_audio + (S - 1) / fs, tactile_times[-1] + frame_interval)
    if start_time is not None:
        first = max(first, float(start_time))
    if end_time is not None:
        last = min(last, float(end_time))
    k0 = math.ceil((first - tol) * rate_hz)
    k1 = math.floor((last + tol) * rate_hz)
    if k1 < k0:
        raise AlignmentError(
            f"no sample time on the 1/{rate_hz:g} s grid has a pose, a tactile frame and a full "
            f"{audio_window_s} s audio window: they overlap from {first:.4f} s to {last:.4f} s "
            f"(poses {pose_times[0]:.4f}..{pose_times[-1]:.4f} s, tactile {tactile_times[0]:.4f}.."
            f"{tactile_times[-1]:.4f} s, audio {t0_audio:.4f}..{t0_audio + (S - 1) / fs:.4f} s)")
    k = np.arange(k0, k1 + 1)
    t = k / rate_hz

    tactile_index = np.searchsorted(tactile_times, t + tol, side="right") - 1
    audio_end_index = np.floor((t + tol - t0_audio) * fs).astype(np.int64)
    audio_end_index = np.minimum(audio_end_index, S - 1)  # only the 1 ns rounding can exceed it
    assert tactile_index.min() >= 0 and audio_end_index.min() >= W - 1
    windows = sliding_window_view(np.asarray(raw.audio, dtype=np.float32), W)
    return {
        "time": t.astype(np.float64),
        "X_WE": interpolate_poses(pose_times, np.asarray(raw.poses, dtype=float), t),
        "tactile": np.ascontiguousarray(raw.tactile_images[tactile_index]),
        "audio": np.ascontiguousarray(windows[audio_end_index - (W - 1)]),
        "tactile_index": tactile_index.astype(np.int64),
        "audio_end_index": audio_end_index,
    }


def delta_pose_actions(X_WE: np.ndarray) -> np.ndarray:
    """(T,6) actions: row k takes X_WE[k] to X_WE[k+1] (`DeltaPoseBetween`); the last row is zeros."""
    from pydrake.math import RigidTransform

    from mimictouch_drake.actions import DeltaPoseBetween

    actions = np.zeros((len(X_WE), 6))
    transforms = [RigidTransform(np.asarray(X)) for X in X_WE]
    for i in range(len(X_WE) - 1):
        actions[i] = DeltaPoseBetween(transforms[i], transforms[i + 1])
    return actions


def _sample_phases(phases, phase_times, time: np.ndarray) -> np.ndarray:
    if phases is None:
        return np.full(len(time), -1, np.int8)
    labels = np.asarray(phases)
    if labels.ndim != 1 or (labels.size and not np.issubdtype(labels.dtype, np.integer)):
        raise AlignmentError(f"phases: expected a 1-D array of integer labels, got {labels.dtype} "
                             f"{labels.shape}")
    bad = ~np.isin(labels, list(PHASES))
    if bad.any():
        raise AlignmentError(f"phases: labels must be in {sorted(PHASES)}, got "
                             f"{sorted(set(labels[bad].tolist()))}")
    if phase_times is None:
        if len(labels) != len(time):
            raise AlignmentError(f"phases: expected one label per aligned sample ({len(time)}), got "
                                 f"{len(labels)}; pass phase_times to sample labels given at other times")
        return labels.astype(np.int8)
    phase_times = np.asarray(phase_times, dtype=float)
    if phase_times.shape != labels.shape:
        raise AlignmentError(f"phase_times: expected {labels.shape} to match phases, got "
                             f"{phase_times.shape}")
    _check_times("phase_times", phase_times)
    index = np.searchsorted(phase_times, time + TIME_TOLERANCE_S, side="right") - 1
    out = np.full(len(time), -1, np.int8)
    out[index >= 0] = labels[index[index >= 0]]
    return out


def make_trajectory(raw: RawStreams, *, source: str, outcome: str, scenario: str, seed: int,
                    calibration: np.ndarray, phases: Sequence[int] | None = None,
                    phase_times: Sequence[float] | None = None, rate_hz: float = 15.0,
                    audio_window_s: float = 0.5, start_time: float | None = None,
                    end_time: float | None = None, keep_raw: bool = True) -> Trajectory:
    """Aligns `raw` (poses already in the robot base frame) and builds a validated Trajectory.

    `calibration` is the X_robot_camera that brought the poses into the robot frame (recorded, not
    applied; identity for simulated or robot poses). `phases`: None (all -1, unknown), one label per
    aligned sample, or labels at `phase_times` (each sample takes the latest label at or before it,
    -1 before the first). `keep_raw` stores `raw` in the trajectory."""
    aligned = align_streams(raw, rate_hz=rate_hz, audio_window_s=audio_window_s,
                            start_time=start_time, end_time=end_time)
    time = aligned["time"]
    traj = Trajectory(
        time=time, X_WE=aligned["X_WE"], tactile=aligned["tactile"], audio=aligned["audio"],
        action=delta_pose_actions(aligned["X_WE"]), serial=np.arange(len(time), dtype=np.int64),
        phase=_sample_phases(phases, phase_times, time), source=source, outcome=outcome,
        scenario=scenario, seed=int(seed), calibration=np.array(calibration, dtype=np.float64),
        rate_hz=float(rate_hz), audio_rate_hz=float(raw.audio_rate), raw=raw if keep_raw else None)
    traj.validate("make_trajectory")
    return traj
