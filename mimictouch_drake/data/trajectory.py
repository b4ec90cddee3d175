"""Trajectory: one aligned demonstration in memory, and its validation (the fields: data/schema.py)."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from mimictouch_drake.data.raw_streams import RawStreams, RawStreamsError
from mimictouch_drake.data.schema import (ACTION_TOLERANCE, ARRAY_FIELDS, OUTCOMES, PHASES, SOURCES,
                                          TIME_TOLERANCE, DatasetError)


def _is_rigid(X: np.ndarray, tol: float = 1e-6) -> bool:
    R = X[..., :3, :3]
    bottom_ok = np.allclose(X[..., 3, :], [0.0, 0.0, 0.0, 1.0], atol=tol)
    ortho = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max() <= tol if R.size else True
    det_ok = np.all(np.abs(np.linalg.det(R) - 1.0) <= tol) if R.size else True
    return bool(bottom_ok and ortho and det_ok)


def _rpy_to_matrix(rpy: np.ndarray) -> np.ndarray:
    """Drake's RollPitchYaw convention, vectorized: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy[..., 0], rpy[..., 1], rpy[..., 2]
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    R = np.empty(rpy.shape[:-1] + (3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


@dataclass
class Trajectory:
    """One demonstration, aligned to `rate_hz` (see the module docstring for every field)."""

    time: np.ndarray  # (T,) float64 s
    X_WE: np.ndarray  # (T, 4, 4) float64
    tactile: np.ndarray  # (T, H, W, 3) uint8
    audio: np.ndarray  # (T, Wa) float32
    action: np.ndarray  # (T, 6) float64
    serial: np.ndarray  # (T,) int64
    phase: np.ndarray  # (T,) int8
    source: str
    outcome: str
    scenario: str
    seed: int
    calibration: np.ndarray = field(default_factory=lambda: np.eye(4))  # X_robot_camera
    rate_hz: float = 15.0
    audio_rate_hz: float = 44100.0
    raw: RawStreams | None = None

    def __len__(self) -> int:
        return len(self.time)

    def validate(self, where: str = "Trajectory") -> None:
        """Raises DatasetError naming `where` and the field for any shape, dtype or value that is wrong."""

        def fail(name, message):
            raise DatasetError(f"{where}: {name}: {message}")

        def check_array(name, shape, dtype):
            a = getattr(self, name)
            if not isinstance(a, np.ndarray):
                fail(name, f"expected a numpy array, got {type(a).__name__}")
            if a.dtype != dtype:
                fail(name, f"expected dtype {np.dtype(dtype).name}, got {a.dtype}")
            if len(shape) != a.ndim or any(s is not None and s != n for s, n in zip(shape, a.shape)):
                text = "(" + ", ".join("?" if s is None else str(s) for s in shape) + ")"
                fail(name, f"expected shape {text}, got {a.shape}")
            if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
                fail(name, "contains NaN or infinite values")
            return a

        if not isinstance(self.time, np.ndarray) or self.time.ndim != 1:
            fail("time", f"expected a 1-D float64 array, got {getattr(self.time, 'shape', self.time)}")
        lengths = {name: (len(getattr(self, name)) if isinstance(getattr(self, name), np.ndarray)
                          and getattr(self, name).ndim else None) for name in ARRAY_FIELDS}
        if len(set(lengths.values())) > 1:
            majority = Counter(lengths.values()).most_common(1)[0][0]
            odd = [name for name, n in lengths.items() if n != majority]
            fail(odd[0], f"has {lengths[odd[0]]} samples where the other fields have {majority} "
                         f"(lengths {lengths})")
        T = len(self.time)
        if T < 1:
            fail("time", "a trajectory needs at least one sample")
        check_array("time", (T,), np.float64)
        X = check_array("X_WE", (T, 4, 4), np.float64)
        check_array("tactile", (T, None, None, 3), np.uint8)
        check_array("audio", (T, None), np.float32)
        a = check_array("action", (T, 6), np.float64)
        s = check_array("serial", (T,), np.int64)
        ph = check_array("phase", (T,), np.int8)
        c = check_array("calibration", (4, 4), np.float64)

        for name, value, allowed in (("source", self.source, SOURCES),
                                     ("outcome", self.outcome, OUTCOMES)):
            if value not in allowed:
                fail(name, f"expected one of {list(allowed)}, got {value!r}")
        if not isinstance(self.scenario, str):
            fail("scenario", f"expected a string, got {type(self.scenario).__name__}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)):
            fail("seed", f"expected an integer, got {self.seed!r}")
        for name in ("rate_hz", "audio_rate_hz"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) \
                    or not np.isfinite(v) or v <= 0:
                fail(name, f"expected a positive number of Hz, got {v!r}")
        if self.audio.shape[1] < 1:
            fail("audio", "the audio window has no samples")
        if self.tactile.shape[1] < 1 or self.tactile.shape[2] < 1:
            fail("tactile", f"empty images {self.tactile.shape}")

        if T > 1:
            dt = np.diff(self.time)
            if np.abs(dt - 1.0 / self.rate_hz).max() > TIME_TOLERANCE:
                fail("time", f"expected samples every 1/rate_hz = {1.0 / self.rate_hz:.9f} s, got "
                             f"spacings from {dt.min():.9f} to {dt.max():.9f} s")
        if not _is_rigid(X):
            fail("X_WE", "expected rigid transforms (orthonormal rotation with det +1, last row "
                         "[0 0 0 1])")
        if not _is_rigid(c):
            fail("calibration", "expected a rigid transform (X_robot_camera)")
        if not np.array_equal(s, np.arange(T)):
            fail("serial", f"expected 0 .. {T - 1} in order")
        bad = ~np.isin(ph, list(PHASES))
        if bad.any():
            fail("phase", f"expected values in {sorted(PHASES)}, got {sorted(set(ph[bad].tolist()))} "
                          f"(first at sample {int(np.argmax(bad))})")
        if np.any(a[-1] != 0.0):
            fail("action", f"the last sample's action must be zeros, got {a[-1].tolist()}")
        if T > 1:
            # Each action must take its pose to the next one (ApplyDeltaPose's convention).
            dp_err = np.abs(X[:-1, :3, 3] + a[:-1, :3] - X[1:, :3, 3]).max()
            R_next = _rpy_to_matrix(a[:-1, 3:]) @ X[:-1, :3, :3]
            dR_err = np.abs(R_next - X[1:, :3, :3]).max()
            if max(dp_err, dR_err) > ACTION_TOLERANCE:
                k = int(np.argmax(np.abs(R_next - X[1:, :3, :3]).reshape(T - 1, -1).max(1)
                                  + np.abs(X[:-1, :3, 3] + a[:-1, :3] - X[1:, :3, 3]).max(1)))
                fail("action", f"action {k} does not take X_WE[{k}] to X_WE[{k + 1}] (translation "
                               f"error {dp_err:.2e} m, rotation error {dR_err:.2e})")
        if self.raw is not None:
            if not isinstance(self.raw, RawStreams):
                fail("raw", f"expected RawStreams or None, got {type(self.raw).__name__}")
            try:
                self.raw.validate(f"{where}: raw")
            except RawStreamsError as e:
                raise DatasetError(str(e)) from None
            if self.raw.tactile_images.shape[1:] != self.tactile.shape[1:]:
                fail("raw.tactile_images", f"frame shape {self.raw.tactile_images.shape[1:]} differs "
                                           f"from tactile {self.tactile.shape[1:]}")
            if float(self.raw.audio_rate) != float(self.audio_rate_hz):
                fail("raw.audio_rate", f"{self.raw.audio_rate} Hz differs from audio_rate_hz "
                                       f"{self.audio_rate_hz}")
