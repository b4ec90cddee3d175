"""SensorTap: the simulated station's tactile frames and audio, fed to the bench's sources."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from pydrake.common.value import Value
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageRgb8U

if TYPE_CHECKING:
    from mimictouch_drake.hardware.audio_sources import AudioQueue
    from mimictouch_drake.hardware.frame_sources import FrameQueue


class SensorTap(LeafSystem):
    """Publishes the simulated `tactile_image` into a FrameQueue every 1/tactile_rate s and the
    newest `audio_chunk` into an AudioQueue every 1/audio_rate s, both from `offset`, so that the
    hardware station's GelSightCamera and MicrophoneSource (at the same rates and offset) read
    what the simulated sensors made. With `offset` one plant step, a frame or chunk made at t_k
    is read at t_k + offset and reaches the policy at t_(k+1), as in the simulated station.

    .. pydrake_system::

        name: SensorTap
        input_ports:
        - tactile_image
        - audio_chunk
    """

    def __init__(self, *, frame_queue: FrameQueue, audio_queue: AudioQueue, tactile_rate: float,
                 audio_rate: float,
                 audio_chunk_size: int, offset: float):
        super().__init__()
        self._frames, self._audio = frame_queue, audio_queue
        self._image = self.DeclareAbstractInputPort("tactile_image", Value(ImageRgb8U()))
        self._chunk = self.DeclareVectorInputPort("audio_chunk", audio_chunk_size)
        self.DeclarePeriodicPublishEvent(1.0 / tactile_rate, offset, self._publish_frame)
        self.DeclarePeriodicPublishEvent(1.0 / audio_rate, offset, self._publish_audio)

    def _publish_frame(self, context):
        self._frames.put(np.array(self._image.Eval(context).data, copy=True))

    def _publish_audio(self, context):
        self._audio.put(self._chunk.Eval(context))
