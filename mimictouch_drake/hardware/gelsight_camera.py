"""GelSightCamera: a GelSight Mini (or a replayed recording) as the station's tactile image."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from pydrake.common.value import Value
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageRgb8U

if TYPE_CHECKING:
    from mimictouch_drake.hardware.frame_sources import FrameSource


def _image(pixels: np.ndarray) -> ImageRgb8U:
    height, width = pixels.shape[:2]
    image = ImageRgb8U(width, height)
    image.mutable_data[:] = pixels
    return image


class GelSightCamera(LeafSystem):
    """Reads frames from a frame source (see `frame_sources`) at `rate` and gives them in the
    simulated sensor's format: ImageRgb8U, `height` x `width` x 3.

    Each frame is cropped to `crop` = [x, y, width, height] in raw pixels (all zeros: the whole
    frame) and resized to width x height (cv2 INTER_AREA). At initialization the mean of up to
    `background_frames` frames (at least one, each awaited up to `frame_timeout` s) becomes the
    background image (the unpressed gel; the `background` output) and the first tactile image.
    Every 1/rate s (from `offset`) the newest frame the source has replaces the image; with no
    new frame the image is held and `frames_missed` counts up.

    .. pydrake_system::

        name: GelSightCamera
        output_ports:
        - tactile_image
        - background
        - frames_missed
    """

    def __init__(self, *, frames: FrameSource, width: int, height: int, rate: float,
                 crop: Sequence[int] = (0, 0, 0, 0),
                 background_frames: int = 1, frame_timeout: float = 2.0, offset: float = 0.0):
        super().__init__()
        import cv2

        if width <= 0 or height <= 0 or not rate > 0:
            raise ValueError(f"GelSightCamera: width, height and rate must be > 0, got "
                             f"{width}, {height}, {rate}")
        if len(crop) != 4 or min(crop) < 0:
            raise ValueError(f"GelSightCamera: crop must be [x, y, width, height] >= 0, got {crop}")
        if background_frames < 1:
            raise ValueError(f"GelSightCamera: background_frames must be >= 1, got {background_frames}")
        self._cv2 = cv2
        self._frames = frames  # the device stays open as long as the system lives
        self._size = (int(width), int(height))
        self._crop = tuple(int(c) for c in crop)
        self._background_frames = int(background_frames)
        self._timeout = float(frame_timeout)
        blank = ImageRgb8U(width, height)
        self._image = self.DeclareAbstractState(Value(blank))
        self._background = self.DeclareAbstractState(Value(ImageRgb8U(width, height)))
        self._missed = self.DeclareDiscreteState(1)
        self.DeclareInitializationUnrestrictedUpdateEvent(self._capture_background)
        self.DeclarePeriodicUnrestrictedUpdateEvent(1.0 / rate, offset, self._update)
        self.DeclareStateOutputPort("tactile_image", self._image)
        self.DeclareStateOutputPort("background", self._background)
        self.DeclareStateOutputPort("frames_missed", self._missed)

    def Process(self, frame: np.ndarray) -> np.ndarray:
        """Crop and resize one raw RGB frame to the station's image (height x width x 3)."""
        frame = np.asarray(frame)
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise RuntimeError(f"GelSightCamera: {self._frames.name} gave a {frame.dtype} frame "
                               f"of shape {frame.shape}; expected RGB uint8 (h x w x 3)")
        x, y, w, h = self._crop
        if w and h:
            if x + w > frame.shape[1] or y + h > frame.shape[0]:
                raise RuntimeError(
                    f"GelSightCamera: hardware.gelsight.crop {list(self._crop)} does not fit in "
                    f"the {frame.shape[1]} x {frame.shape[0]} frames of {self._frames.name}")
            frame = frame[y:y + h, x:x + w]
        if (frame.shape[1], frame.shape[0]) != self._size:
            frame = self._cv2.resize(frame, self._size, interpolation=self._cv2.INTER_AREA)
        return frame

    def _capture_background(self, context, state):
        frames = []
        for _ in range(self._background_frames):
            frame = self._frames.read(self._timeout)
            if frame is None:
                break
            frames.append(self.Process(frame).astype(np.float64))
        if not frames:
            raise RuntimeError(
                f"GelSightCamera: {self._frames.name} gave no frame within {self._timeout} s for "
                "the background; check that the camera streams (e.g. `ffplay /dev/video0`) or "
                "that the recording is not empty")
        background = _image(np.round(np.mean(frames, axis=0)).astype(np.uint8))
        state.get_mutable_abstract_state(self._background).set_value(background)
        state.get_mutable_abstract_state(self._image).set_value(background)
        state.get_mutable_discrete_state(self._missed).set_value([0.0])

    def _update(self, context, state):
        frame = self._frames.read(0.0)
        if frame is None:
            missed = context.get_discrete_state(self._missed).value()[0]
            state.get_mutable_discrete_state(self._missed).set_value([missed + 1])
            return
        state.get_mutable_abstract_state(self._image).set_value(_image(self.Process(frame)))
