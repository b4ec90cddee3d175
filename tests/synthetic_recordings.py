"""A synthesized recording of a human tactile demonstration, in the layout `demos/ingest.py` reads
(tracking-camera frames of an ArUco marker, GelSight frames, a WAV, calibration), of a known
fingertip motion: what the ingest tests check the processing against."""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import cv2
import numpy as np
import scipy.io.wavfile

from mimictouch_drake.demos import aruco
from mimictouch_drake.demos.calibration import (invert_transform, make_transform,
                                                simulate_calibration_poses)
from mimictouch_drake.files import WriteAtomically


def _rot_x(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def _rotvec_matrix(r: np.ndarray) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(r, dtype=float).reshape(3, 1))[0]


DEFAULT_X_ROBOT_CAMERA = make_transform(_rot_x(math.pi), [0.5, 0.0, 0.7])  # looking straight down
DEFAULT_X_FINGERTIP_MARKER = make_transform(_rot_x(math.pi), [0.0, 0.0, -0.01])  # 1 cm above, up


def synthetic_fingertip_pose(t: float, duration_s: float) -> np.ndarray:
    """X_RF of the synthetic demonstration at time t: a slow descent with a small circle and a tilt of
    about 20 degrees that varies (so the marker's orientation is well observed)."""
    s = t / duration_s
    p = [0.5 + 0.02 * math.sin(2 * math.pi * 0.3 * t), 0.02 * math.cos(2 * math.pi * 0.3 * t) - 0.02,
         0.5 - 0.03 * s]
    tilt = [0.3 + 0.1 * math.sin(2 * math.pi * 0.4 * t), 0.2 * math.cos(2 * math.pi * 0.25 * t), 0.2 * s]
    return make_transform(_rotvec_matrix(tilt) @ _rot_x(math.pi), p)


def _write_png(path: Path, image: np.ndarray) -> None:
    ok, data = cv2.imencode(".png", image)
    if not ok:
        raise RuntimeError(f"{path}: PNG encoding failed")
    WriteAtomically(path, data.tobytes())


def _write_times(path: Path, names, times) -> None:
    lines = ["file,time_s"] + [f"{n},{t!r}" for n, t in zip(names, times)]
    WriteAtomically(path, ("\n".join(lines) + "\n").encode())


def synthesize_recording(directory: str | Path, *, duration_s: float = 3.0, camera_rate_hz: float = 60.0,
                         tactile_rate_hz: float = 15.0, audio_rate: int = 44100,
                         audio_start_time_s: float = -0.6, audio_end_time_s: float | None = None,
                         tactile_shape=(30, 40), seed: int = 0, calibration: str = "pairs",
                         X_robot_camera=None, spike_frames=(), source: str = "human",
                         outcome: str = "success", scenario: str = "synthetic") -> dict:
    """Writes a complete recording (layout in the module docstring) of a known fingertip motion.

    Camera frames at t = k / camera_rate_hz for k = 0 .. duration*rate show the marker rendered at its
    true pose (`aruco.render_marker_image`, 320x240, 4 cm marker, fx = fy = 300); frames listed in
    `spike_frames` show it 15 mm off (tracking outliers). Tactile frames at t = k / tactile_rate_hz
    over the same span are RGB images whose red channel is the frame index; the WAV is a 440 Hz tone
    plus noise from `audio_start_time_s` to `audio_end_time_s` (default: duration + 0.1 s).
    `calibration`: "pairs" writes six simulated noisy pose pairs, "matrix" the true X_robot_camera.

    Returns the ground truth: `X_robot_camera`, `camera_times`, `X_RF` (the true fingertip poses at
    the camera times), `tactile_times`, `audio_start_time_s`, `audio_rate`, `audio_samples`."""
    directory = Path(directory)
    rng = np.random.default_rng(seed)
    X_RC = DEFAULT_X_ROBOT_CAMERA if X_robot_camera is None else np.asarray(X_robot_camera, float)
    intrinsics = aruco.CameraIntrinsics(fx=300.0, fy=300.0, cx=160.0, cy=120.0, marker_length_m=0.04,
                                        marker_id=7, X_fingertip_marker=DEFAULT_X_FINGERTIP_MARKER)
    X_CR = invert_transform(X_RC)

    n_camera = int(math.floor(duration_s * camera_rate_hz + 1e-9)) + 1
    camera_times = np.arange(n_camera) / camera_rate_hz
    names, truth = [], []
    for k, t in enumerate(camera_times):
        X_RF = synthetic_fingertip_pose(float(t), duration_s)
        truth.append(X_RF)
        X_CM = X_CR @ X_RF @ intrinsics.X_fingertip_marker
        if k in spike_frames:
            X_CM = X_CM.copy()
            X_CM[:3, 3] += [0.015, 0.0, 0.0]
        name = f"{k:06d}.png"
        _write_png(directory / "camera" / name,
                   aruco.render_marker_image(X_CM, intrinsics, marker_id=intrinsics.marker_id))
        names.append(name)
    _write_times(directory / "camera_times.csv", names, camera_times.tolist())

    n_tactile = int(math.floor(duration_s * tactile_rate_hz + 1e-9)) + 1
    tactile_times = np.arange(n_tactile) / tactile_rate_hz
    names = []
    for k in range(n_tactile):
        rgb = np.zeros(tuple(tactile_shape) + (3,), np.uint8)
        rgb[..., 0] = k % 256
        rgb[..., 1] = rng.integers(0, 256, tuple(tactile_shape), dtype=np.uint8)
        name = f"{k:06d}.png"
        _write_png(directory / "gelsight" / name, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        names.append(name)
    _write_times(directory / "gelsight_times.csv", names, tactile_times.tolist())

    end = duration_s + 0.1 if audio_end_time_s is None else audio_end_time_s
    n_audio = int(round((end - audio_start_time_s) * audio_rate)) + 1
    t_audio = audio_start_time_s + np.arange(n_audio) / audio_rate
    audio = (0.3 * np.sin(2 * np.pi * 440.0 * t_audio)
             + 0.05 * rng.standard_normal(n_audio)).astype(np.float32)
    buffer = io.BytesIO()
    scipy.io.wavfile.write(buffer, int(audio_rate), audio)
    WriteAtomically(directory / "microphone.wav", buffer.getvalue())

    WriteAtomically(directory / "camera_intrinsics.json",
                    json.dumps(intrinsics.to_json(), indent=1).encode())
    if calibration == "pairs":
        robot, camera = simulate_calibration_poses(X_RC, 6, rng)
        data = {"robot_poses": robot.tolist(), "camera_poses": camera.tolist()}
    elif calibration == "matrix":
        data = {"X_robot_camera": X_RC.tolist()}
    else:
        raise ValueError(f"calibration: expected 'pairs' or 'matrix', got {calibration!r}")
    WriteAtomically(directory / "calibration.json", json.dumps(data, indent=1).encode())
    meta = {"source": source, "outcome": outcome, "scenario": scenario, "seed": seed,
            "microphone_start_time_s": audio_start_time_s}
    WriteAtomically(directory / "meta.json", json.dumps(meta, indent=1).encode())
    return {"X_robot_camera": X_RC, "camera_times": camera_times, "X_RF": np.array(truth),
            "tactile_times": tactile_times, "audio_start_time_s": audio_start_time_s,
            "audio_rate": float(audio_rate), "audio_samples": n_audio}
