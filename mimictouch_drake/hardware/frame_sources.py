"""Where tactile frames come from: a live camera, a video file, a folder of images, or a queue.

Each source gives RGB uint8 frames (height x width x 3) through `read(timeout)`: the newest frame
not given before, or None when there is none (yet, or any more); and is closed with `close()`.
Live cameras are read by a background thread so that `read` never waits for the camera.
"""

from __future__ import annotations

import collections
import threading
import time
from pathlib import Path
from typing import Protocol

import numpy as np

from mimictouch_drake.hardware.config import GelSightCameraConfig


class FrameSource(Protocol):
    """What the GelSight camera system reads frames from."""

    def read(self, timeout: float = 0.0) -> np.ndarray | None: ...

    def close(self) -> None: ...


IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def _cv2():
    try:
        import cv2
    except ImportError as e:
        raise RuntimeError("GelSight camera: OpenCV is not installed (import cv2 failed: "
                           f"{e}); pip install opencv-python-headless") from None
    return cv2


def _to_rgb(frame: np.ndarray, cv2) -> np.ndarray:
    if frame.ndim == 2:
        return cv2.cvtColor(frame, cv2.COLOR_GRAY2RGB)
    if frame.shape[2] == 4:
        return cv2.cvtColor(frame, cv2.COLOR_BGRA2RGB)
    return cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)


class CameraFrames:
    """A camera device through cv2.VideoCapture: an index ("0") or a path ("/dev/video2")."""

    def __init__(self, device: str | int):
        cv2 = _cv2()
        self.name = f"camera '{device}'"
        text = str(device)
        target = int(text) if text.isdigit() else text
        how = ("plug the GelSight Mini in, list the cameras with `ls /dev/video*` or "
               "`v4l2-ctl --list-devices`, check that your user may read them (the `video` "
               "group) and that no other program holds the camera, then set "
               "hardware.gelsight.device to its index or path")
        if isinstance(target, str) and not Path(target).exists():
            raise RuntimeError(f"GelSight camera: no camera device '{text}' (the path does not "
                               f"exist); {how}")
        self._capture = cv2.VideoCapture(target)
        if not self._capture.isOpened():
            self._capture.release()
            raise RuntimeError(f"GelSight camera: cv2.VideoCapture could not open camera "
                               f"'{text}'; {how}")
        self._cv2 = cv2
        self._lock = threading.Condition()
        self._frame = None
        self._running = True
        self._thread = threading.Thread(target=self._grab, name=f"gelsight-{text}", daemon=True)
        self._thread.start()

    def _grab(self):
        while self._running:
            ok, frame = self._capture.read()
            if not ok:
                time.sleep(0.005)
                continue
            with self._lock:
                self._frame = frame
                self._lock.notify_all()

    def read(self, timeout: float = 0.0) -> np.ndarray | None:
        with self._lock:
            if self._frame is None and timeout > 0:
                self._lock.wait_for(lambda: self._frame is not None, timeout)
            frame, self._frame = self._frame, None
        return None if frame is None else _to_rgb(frame, self._cv2)

    def close(self) -> None:
        self._running = False
        self._thread.join(timeout=1.0)
        self._capture.release()


class VideoFileFrames:
    """A recorded video, one frame per read, in order (None after the last)."""

    def __init__(self, path: Path | str):
        cv2 = _cv2()
        self.name = f"video '{path}'"
        if not Path(path).is_file():
            raise RuntimeError(f"tactile replay: no video file '{path}' "
                               "(hardware.gelsight.device with source: video)")
        self._capture = cv2.VideoCapture(str(path))
        if not self._capture.isOpened():
            raise RuntimeError(f"tactile replay: cv2.VideoCapture cannot decode '{path}'; "
                               "convert it to an MP4 (H.264) or AVI (MJPG) file")
        self._cv2 = cv2

    def read(self, timeout: float = 0.0) -> np.ndarray | None:
        ok, frame = self._capture.read()
        return _to_rgb(frame, self._cv2) if ok else None

    def close(self) -> None:
        self._capture.release()


class ImageFolderFrames:
    """A folder of frames (PNG, JPEG, ...), one per read in name order (None after the last)."""

    def __init__(self, folder: Path | str):
        self._cv2 = _cv2()
        self.name = f"image folder '{folder}'"
        folder = Path(folder)
        if not folder.is_dir():
            raise RuntimeError(f"tactile replay: no image folder '{folder}' "
                               "(hardware.gelsight.device with source: images)")
        self._files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not self._files:
            raise RuntimeError(f"tactile replay: '{folder}' holds no images "
                               f"({', '.join(IMAGE_SUFFIXES)})")
        self._next = 0

    def read(self, timeout: float = 0.0) -> np.ndarray | None:
        if self._next >= len(self._files):
            return None
        path = self._files[self._next]
        self._next += 1
        frame = self._cv2.imread(str(path), self._cv2.IMREAD_UNCHANGED)
        if frame is None:
            raise RuntimeError(f"tactile replay: cannot read image '{path}'")
        if frame.dtype != np.uint8:
            raise RuntimeError(f"tactile replay: '{path}' has {frame.dtype} pixels; expected "
                               "8-bit images")
        return _to_rgb(frame, self._cv2)

    def close(self) -> None:
        pass


class FrameQueue:
    """In-process frames (the bench's simulated sensor): `put` RGB frames, `read` the newest."""

    name = "frame queue"

    def __init__(self):
        self._frames = collections.deque(maxlen=1)
        self._lock = threading.Lock()

    def put(self, frame: np.ndarray) -> None:
        frame = np.array(frame, dtype=np.uint8)
        if frame.ndim != 3 or frame.shape[2] != 3:
            raise ValueError(f"FrameQueue: expected an RGB frame (h x w x 3), got {frame.shape}")
        with self._lock:
            self._frames.append(frame)

    def read(self, timeout: float = 0.0) -> np.ndarray | None:
        with self._lock:
            return self._frames.pop() if self._frames else None

    def close(self) -> None:
        pass


def OpenFrameSource(config: GelSightCameraConfig) -> FrameSource:
    """The frame source a GelSightCameraConfig names."""
    if config.source == "device":
        return CameraFrames(config.device)
    if config.source == "video":
        return VideoFileFrames(config.device)
    if config.source == "images":
        return ImageFolderFrames(config.device)
    raise ValueError(f"hardware.gelsight.source: unknown source '{config.source}'")
