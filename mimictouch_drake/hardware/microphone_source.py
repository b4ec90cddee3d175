"""MicrophoneSource: the contact microphone (or a replayed WAV) as the station's audio ports."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import Value
from pydrake.systems.framework import LeafSystem

from mimictouch_drake.hardware.audio_sources import AudioSource, ResamplerState, StreamResampler

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class _Stream:
    resampler: ResamplerState
    fifo: np.ndarray  # resampled samples not yet given out
    owed: float  # fractional source samples carried to the next read


class MicrophoneSource(LeafSystem):
    """Reads an audio source (see `audio_sources`) and gives the simulated microphone's ports.

    Every 1/update_rate s (from `offset`) the samples that arrived since the last update
    (`source.sample_rate / update_rate` of them, fractions carried, for a replay) are resampled
    to `sample_rate` (StreamResampler, its state carried across updates) and queued; the oldest
    `sample_rate / update_rate` queued samples (2,940) become `audio_chunk`, and `audio_window`
    (the latest `window_duration`, 22,050 samples) shifts by one chunk. The window starts
    silent. If fewer samples than a chunk are queued (the device is late) the chunk is padded
    with zeros, and if more than a window's worth pile up (the diagram is late) the oldest are
    dropped; both are counted, in samples, on `underrun_overrun`, and logged once.

    .. pydrake_system::

        name: MicrophoneSource
        output_ports:
        - audio_window
        - audio_chunk
        - underrun_overrun
    """

    def __init__(self, *, audio: AudioSource, sample_rate: float, window_duration: float,
                 update_rate: float,
                 offset: float = 0.0):
        super().__init__()
        chunk = sample_rate / update_rate
        window = window_duration * sample_rate
        if abs(chunk - round(chunk)) > 1e-6 or abs(window - round(window)) > 1e-6 or chunk < 1:
            raise ValueError(f"MicrophoneSource: sample_rate / update_rate ({chunk}) and "
                             f"window_duration * sample_rate ({window}) must be whole numbers")
        self._audio = audio  # the device stays open as long as the system lives
        self._chunk_size, self._window_size = int(round(chunk)), int(round(window))
        self._per_update = audio.sample_rate / update_rate
        self._resampler = StreamResampler(audio.sample_rate, sample_rate)
        self._stream = self.DeclareAbstractState(Value(self._initial_stream()))
        self._window = self.DeclareDiscreteState(self._window_size)
        self._chunk = self.DeclareDiscreteState(self._chunk_size)
        self._counts = self.DeclareDiscreteState(2)
        self._warned = False
        self.DeclareInitializationUnrestrictedUpdateEvent(self._reset)
        self.DeclarePeriodicUnrestrictedUpdateEvent(1.0 / update_rate, offset, self._update)
        self.DeclareStateOutputPort("audio_window", self._window)
        self.DeclareStateOutputPort("audio_chunk", self._chunk)
        self.DeclareStateOutputPort("underrun_overrun", self._counts)

    def _initial_stream(self) -> _Stream:
        return _Stream(self._resampler.initial_state(), np.zeros(0, dtype=np.float32), 0.0)

    def _reset(self, context, state):
        state.get_mutable_abstract_state(self._stream).set_value(self._initial_stream())
        for index, size in ((self._window, self._window_size), (self._chunk, self._chunk_size),
                            (self._counts, 2)):
            state.get_mutable_discrete_state(index).set_value(np.zeros(size))

    def _update(self, context, state):
        stream = context.get_abstract_state(self._stream).get_value()
        wanted = stream.owed + self._per_update
        x = self._audio.read(int(wanted))
        y, resampler = self._resampler.step(x, stream.resampler)
        fifo = np.concatenate((stream.fifo, y))
        under, over = context.get_discrete_state(self._counts).value()
        if len(fifo) < self._chunk_size:
            under += self._chunk_size - len(fifo)
            fifo = np.concatenate((fifo, np.zeros(self._chunk_size - len(fifo), np.float32)))
        chunk, fifo = fifo[:self._chunk_size], fifo[self._chunk_size:]
        if len(fifo) > self._window_size:
            over += len(fifo) - self._window_size
            fifo = fifo[-self._window_size:]
        if (under or over) and not self._warned:
            self._warned = True
            _log.warning("MicrophoneSource: %s is out of step with the diagram (%d samples "
                         "padded, %d dropped so far)", self._audio.name, under, over)
        window = context.get_discrete_state(self._window).value()
        state.get_mutable_discrete_state(self._window).set_value(
            np.concatenate((window[self._chunk_size:], chunk)))
        state.get_mutable_discrete_state(self._chunk).set_value(chunk)
        state.get_mutable_discrete_state(self._counts).set_value([under, over])
        owed = wanted - int(wanted)
        state.get_mutable_abstract_state(self._stream).set_value(_Stream(resampler, fifo, owed))
