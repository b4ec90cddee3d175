"""Real recordings of human tactile demonstrations -> aligned trajectories.

Recording directory layout
--------------------------
::

    RECORDING/
      meta.json               {"source": "human", "outcome": "success", "scenario": "round_peg",
                               "seed": 0, "microphone_start_time_s": 0.0}
                              optional keys: "lowpass_cutoff_hz" (2.0), "rate_hz" (15.0),
                              "audio_window_s" (0.5)
      camera_intrinsics.json  the tracking camera and marker (keys of `aruco.CameraIntrinsics`):
                              fx, fy, cx, cy, width, height, distortion, marker_length_m,
                              aruco_dictionary, marker_id, X_fingertip_marker (4x4, the marker in the
                              fingertip frame)
      camera_times.csv        header `file,time_s`, one row per frame; `file` is relative to camera/
      camera/                 the tracking camera's frames (PNG or any format cv2.imread reads)
      gelsight_times.csv      header `file,time_s`, one row per tactile frame; relative to gelsight/
      gelsight/               tactile frames (colour PNG; stored as OpenCV writes them, read as RGB)
      microphone.wav          mono WAV (int16, int32, uint8 or float); the first sample is at
                              meta.json's microphone_start_time_s; scaled to float32 in [-1, 1]
      calibration.json        {"X_robot_camera": 4x4} or the calibration pairs
                              {"robot_poses": [n 4x4 X_RE], "camera_poses": [n 4x4 X_CH]}
                              (`calibration.hand_eye_calibration`, grip offset taken as identity)

All times are seconds on one clock. Processing (`ingest_recording`): ArUco marker poses X_CM in the
camera frames -> fingertip poses X_CF = X_CM X_FM^-1 -> robot frame X_RF = X_RC X_CF -> IQR outlier
removal and zero-phase low-pass at the camera rate (`filtering.filter_poses`) -> RawStreams ->
`alignment.make_trajectory`. Frames where the marker is not found have no pose: they are reported with
a warning naming the count and the first such frame, never filled in.
"""

from __future__ import annotations

import csv
import io
import math
import warnings
from pathlib import Path

import cv2
import numpy as np
import scipy.io.wavfile

from mimictouch_drake.data.dataset import OUTCOMES, SOURCES, Trajectory
from mimictouch_drake.data.raw_streams import RawStreams
from mimictouch_drake.demos import aruco
from mimictouch_drake.demos.alignment import make_trajectory
from mimictouch_drake.demos.calibration import hand_eye_calibration, invert_transform
from mimictouch_drake.demos.filtering import filter_poses
from mimictouch_drake.files import ReadJsonObject

REQUIRED_FILES = ("meta.json", "camera_intrinsics.json", "camera_times.csv", "gelsight_times.csv",
                  "microphone.wav", "calibration.json")
TIMES_HEADER = ["file", "time_s"]


class RecordingError(ValueError):
    """A recording directory that is incomplete or malformed; the message names the file."""


class MarkerNotFoundWarning(UserWarning):
    """Some camera frames had no fingertip marker; they have no pose."""


# ----------------------------------------------------------------------------------------- reading

def _read_json(path: Path) -> dict:
    return ReadJsonObject(path, RecordingError)


def read_times_csv(path: Path, folder: Path) -> tuple[list[Path], np.ndarray]:
    """Rows of a `file,time_s` CSV: the frame paths (checked to exist) and their times (strictly
    increasing, finite). Errors name the file, the line and what was expected."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise RecordingError(f"{path}: missing") from None
    except (OSError, UnicodeDecodeError) as e:
        raise RecordingError(f"{path}: unreadable ({e})") from None
    rows = list(csv.reader(io.StringIO(text)))
    if not rows or [c.strip() for c in rows[0]] != TIMES_HEADER:
        got = rows[0] if rows else "an empty file"
        raise RecordingError(f"{path}: line 1: expected the header 'file,time_s', got {got}")
    files, times = [], []
    for line, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != 2:
            raise RecordingError(f"{path}: line {line}: expected 2 columns (file, time_s), got {row}")
        name, value = row[0].strip(), row[1].strip()
        try:
            t = float(value)
        except ValueError:
            raise RecordingError(f"{path}: line {line}: time_s: {value!r} is not a number") from None
        if not math.isfinite(t):
            raise RecordingError(f"{path}: line {line}: time_s: {value!r} is not finite")
        if times and t <= times[-1]:
            raise RecordingError(f"{path}: line {line}: time_s: {t} is not after the previous "
                                 f"{times[-1]} (times must be strictly increasing)")
        frame = folder / name
        if not frame.is_file():
            raise RecordingError(f"{path}: line {line}: file: {frame} does not exist")
        files.append(frame)
        times.append(t)
    if not files:
        raise RecordingError(f"{path}: no frames listed")
    return files, np.array(times)


def _read_image(path: Path, flags) -> np.ndarray:
    image = cv2.imread(str(path), flags)
    if image is None:
        raise RecordingError(f"{path}: not a readable image")
    return image


def read_wav(path: Path) -> tuple[np.ndarray, float]:
    """Mono audio as float32 in [-1, 1] and its rate; integer formats are scaled by their full range."""
    try:
        rate, data = scipy.io.wavfile.read(path)
    except FileNotFoundError:
        raise RecordingError(f"{path}: missing") from None
    except (OSError, ValueError) as e:
        raise RecordingError(f"{path}: not a readable WAV file ({e})") from None
    if data.ndim != 1:
        raise RecordingError(f"{path}: expected one channel (the contact microphone), got "
                             f"{data.shape[1]}")
    if data.dtype == np.uint8:
        audio = (data.astype(np.float32) - 128.0) / 128.0
    elif data.dtype.kind == "i":
        audio = data.astype(np.float32) / float(-np.iinfo(data.dtype).min)
    elif data.dtype.kind == "f":
        audio = data.astype(np.float32)
        if not np.all(np.isfinite(audio)):
            raise RecordingError(f"{path}: samples contain NaN or infinity")
    else:
        raise RecordingError(f"{path}: unsupported sample type {data.dtype}")
    return audio, float(rate)


def _meta(directory: Path) -> dict:
    path = directory / "meta.json"
    meta = _read_json(path)
    for key, allowed in (("source", SOURCES), ("outcome", OUTCOMES)):
        if meta.get(key) not in allowed:
            raise RecordingError(f"{path}: {key}: expected one of {list(allowed)}, got "
                                 f"{meta.get(key)!r}")
    if not isinstance(meta.get("scenario"), str):
        raise RecordingError(f"{path}: scenario: expected a string, got {meta.get('scenario')!r}")
    seed = meta.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise RecordingError(f"{path}: seed: expected an integer, got {seed!r}")
    for key, default in (("microphone_start_time_s", None), ("lowpass_cutoff_hz", 2.0),
                         ("rate_hz", 15.0), ("audio_window_s", 0.5)):
        value = meta.get(key, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise RecordingError(f"{path}: {key}: expected a number, got {value!r}")
        meta[key] = float(value)
    return meta


def _matrix(value, where: str) -> np.ndarray:
    X = np.asarray(value, dtype=float) if isinstance(value, list) else None
    if X is None or X.shape != (4, 4) or not np.all(np.isfinite(X)) \
            or not np.allclose(X[3], [0, 0, 0, 1]) \
            or not np.allclose(X[:3, :3].T @ X[:3, :3], np.eye(3), atol=1e-6) \
            or not np.isclose(np.linalg.det(X[:3, :3]), 1.0, atol=1e-6):
        raise RecordingError(f"{where}: expected a 4x4 rigid transform (nested lists)")
    return X


def read_calibration(path: Path) -> np.ndarray:
    """X_robot_camera from calibration.json (a matrix, or the pose pairs to compute it from)."""
    data = _read_json(path)
    if "X_robot_camera" in data:
        return _matrix(data["X_robot_camera"], f"{path}: X_robot_camera")
    if "robot_poses" in data and "camera_poses" in data:
        pairs = {}
        for key in ("robot_poses", "camera_poses"):
            if not isinstance(data[key], list):
                raise RecordingError(f"{path}: {key}: expected a list of 4x4 transforms")
            pairs[key] = [_matrix(X, f"{path}: {key}[{i}]") for i, X in enumerate(data[key])]
        try:
            return hand_eye_calibration(pairs["robot_poses"], pairs["camera_poses"], X_EH=np.eye(4))
        except ValueError as e:
            raise RecordingError(f"{path}: {e}") from None
    raise RecordingError(f"{path}: expected 'X_robot_camera' or both 'robot_poses' and 'camera_poses'")


def ingest_recording(directory: str | Path, *, keep_raw: bool = True) -> Trajectory:
    """Reads, tracks, calibrates, filters and aligns one recording (module docstring)."""
    directory = Path(directory)
    if not directory.is_dir():
        raise RecordingError(f"{directory}: not a recording directory")
    missing = [name for name in REQUIRED_FILES if not (directory / name).is_file()]
    if missing:
        raise RecordingError(f"{directory}: missing {', '.join(missing)} (a recording needs "
                             f"{', '.join(REQUIRED_FILES)})")
    meta = _meta(directory)
    try:
        intrinsics = aruco.load_intrinsics(directory / "camera_intrinsics.json")
    except aruco.ArucoError as e:
        raise RecordingError(str(e)) from None
    X_RC = read_calibration(directory / "calibration.json")

    camera_files, camera_times = read_times_csv(directory / "camera_times.csv", directory / "camera")
    frames = []
    for path in camera_files:
        image = _read_image(path, cv2.IMREAD_GRAYSCALE)
        if image.shape != (intrinsics.height, intrinsics.width):
            raise RecordingError(f"{path}: expected {intrinsics.width}x{intrinsics.height} pixels "
                                 f"(camera_intrinsics.json), got {image.shape[1]}x{image.shape[0]}")
        frames.append(image)
    try:
        times, X_CM = aruco.estimate_marker_poses(zip(camera_times, frames), intrinsics)
    except aruco.ArucoError as e:
        raise RecordingError(f"{directory / 'camera'}: {e}") from None
    found = np.isin(camera_times, times)
    if not found.all():
        first = camera_files[int(np.argmin(found))]
        warnings.warn(f"{directory / 'camera_times.csv'}: marker not found in "
                      f"{int((~found).sum())} of {len(found)} frames (first: {first.name}); "
                      "those frames have no pose", MarkerNotFoundWarning, stacklevel=2)
    if len(times) < 16:
        raise RecordingError(f"{directory / 'camera'}: the marker was found in {len(times)} frames; "
                             "at least 16 are needed to filter the poses")
    X_RF = X_RC @ X_CM @ invert_transform(intrinsics.X_fingertip_marker)
    camera_rate = 1.0 / float(np.median(np.diff(times)))
    try:
        X_RF = filter_poses(X_RF, camera_rate, meta["lowpass_cutoff_hz"])
    except ValueError as e:
        raise RecordingError(f"{directory / 'meta.json'}: lowpass_cutoff_hz: {e}") from None

    tactile_files, tactile_times = read_times_csv(directory / "gelsight_times.csv",
                                                  directory / "gelsight")
    tactile = []
    for path in tactile_files:
        image = cv2.cvtColor(_read_image(path, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        if tactile and image.shape != tactile[0].shape:
            raise RecordingError(f"{path}: expected {tactile[0].shape[1]}x{tactile[0].shape[0]} "
                                 f"pixels like {tactile_files[0].name}, got "
                                 f"{image.shape[1]}x{image.shape[0]}")
        tactile.append(image)
    audio, audio_rate = read_wav(directory / "microphone.wav")

    raw = RawStreams(pose_times=times, poses=X_RF, tactile_times=tactile_times,
                     tactile_images=np.stack(tactile).astype(np.uint8), audio=audio,
                     audio_rate=audio_rate, audio_start_time=meta["microphone_start_time_s"])
    try:
        return make_trajectory(raw, source=meta["source"], outcome=meta["outcome"],
                               scenario=meta["scenario"], seed=meta.get("seed", 0), calibration=X_RC,
                               rate_hz=meta["rate_hz"], audio_window_s=meta["audio_window_s"],
                               keep_raw=keep_raw)
    except ValueError as e:
        raise RecordingError(f"{directory}: {e}") from None
