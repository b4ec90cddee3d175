"""SensorLogger: records the pose, tactile and audio streams of a simulation at their native rates."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import Value
from pydrake.math import RigidTransform
from pydrake.systems.framework import Context, LeafSystem, ValueProducer
from pydrake.systems.sensors import ImageRgb8U

from mimictouch_drake.data.raw_streams import RawStreams


class SensorLogger(LeafSystem):
    """Publishes into a per-context log: X_WE at `pose_rate` (the paper's tracking camera: 60 Hz),
    the tactile image at `tactile_rate` (15 Hz), and each new audio chunk at `audio_chunk_rate`
    (the microphone's window update rate), each with its timestamp.

    Drake publishes at time t before it applies the discrete updates of t, so the sensors' frames
    and chunks are read half a period after they are made and stamped with the time they were
    made: a frame captured at t_k, a chunk covering [t_k - 1/rate, t_k). The pose is a function
    of the plant's state and is stamped when read.

    The log lives in the context (a cache entry that nothing invalidates, as Drake's own
    VectorLogSink does), so each context has its own and a fresh context starts empty;
    `Clear(context)` empties it (resetting the context's state does not).
    `Streams(context)` returns what was recorded as RawStreams.

    .. pydrake_system::

        name: SensorLogger
        input_ports:
        - X_WE
        - tactile_image
        - audio_chunk
    """

    def __init__(self, *, audio_chunk_size: int, audio_rate: float, pose_rate: float = 60.0,
                 tactile_rate: float = 15.0, audio_chunk_rate: float = 15.0):
        super().__init__()
        for name, value in (("pose_rate", pose_rate), ("tactile_rate", tactile_rate),
                            ("audio_chunk_rate", audio_chunk_rate), ("audio_rate", audio_rate),
                            ("audio_chunk_size", audio_chunk_size)):
            if not value > 0:
                raise ValueError(f"SensorLogger: {name} must be > 0, got {value}")
        self._audio_rate = float(audio_rate)
        self._chunk_duration = audio_chunk_size / audio_rate
        self._pose = self.DeclareAbstractInputPort("X_WE", Value(RigidTransform()))
        self._tactile = self.DeclareAbstractInputPort("tactile_image", Value(ImageRgb8U()))
        self._audio = self.DeclareVectorInputPort("audio_chunk", audio_chunk_size)
        self._log = self.DeclareCacheEntry(
            "sensor_log", ValueProducer(allocate=lambda: Value(_EmptyLog()), calc=lambda c, v: None),
            prerequisites_of_calc={self.nothing_ticket()})
        self._tactile_lag = 0.5 / tactile_rate
        self._audio_lag = 0.5 / audio_chunk_rate
        self.DeclarePeriodicPublishEvent(1.0 / pose_rate, 0.0, self._record_pose)
        self.DeclarePeriodicPublishEvent(1.0 / tactile_rate, self._tactile_lag, self._record_tactile)
        self.DeclarePeriodicPublishEvent(1.0 / audio_chunk_rate, self._audio_lag, self._record_audio)

    def _entry(self, context) -> dict:
        return self._log.get_mutable_cache_entry_value(context).GetMutableValueOrThrow()

    def _record_pose(self, context):
        log = self._entry(context)
        log["pose_times"].append(context.get_time())
        log["poses"].append(self._pose.Eval(context).GetAsMatrix4())

    def _record_tactile(self, context):
        log = self._entry(context)
        log["tactile_times"].append(context.get_time() - self._tactile_lag)
        log["tactile_images"].append(np.array(self._tactile.Eval(context).data, copy=True))

    def _record_audio(self, context):
        log = self._entry(context)
        if not log["audio"]:
            log["audio_start_time"] = context.get_time() - self._audio_lag - self._chunk_duration
        log["audio"].append(np.asarray(self._audio.Eval(context), dtype=np.float32).copy())

    def Clear(self, context: Context) -> None:
        """Empties the log of `context` (a reset context records afresh)."""
        self._entry(context).update(_EmptyLog())

    def Streams(self, context: Context) -> RawStreams:
        log = self._entry(context)
        images = log["tactile_images"]
        return RawStreams(
            pose_times=np.asarray(log["pose_times"], dtype=float),
            poses=np.asarray(log["poses"], dtype=float).reshape(-1, 4, 4),
            tactile_times=np.asarray(log["tactile_times"], dtype=float),
            tactile_images=np.stack(images) if images else np.zeros((0, 1, 1, 3), np.uint8),
            audio=np.concatenate(log["audio"]) if log["audio"] else np.zeros(0, np.float32),
            audio_rate=self._audio_rate, audio_start_time=float(log["audio_start_time"]))


def _EmptyLog() -> dict:
    return {"pose_times": [], "poses": [], "tactile_times": [], "tactile_images": [],
            "audio": [], "audio_start_time": 0.0}
