"""Where the contact microphone's audio comes from: an input device, a WAV file, or a queue.

Each source has a `sample_rate` (Hz) and `read(n)`, which returns the next mono samples (float,
full scale [-1, 1]): a live device returns everything that has arrived (n is a hint), a replay
exactly n (fewer at the end of the file); `close()` releases it. `StreamResampler` converts a
stream between rates chunk by chunk, carrying its state, so chunk boundaries leave no trace.
"""

from __future__ import annotations

import collections
import math
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
from scipy import signal
from scipy.io import wavfile

from mimictouch_drake.hardware.config import MicrophoneSourceConfig


class AudioSource(Protocol):
    """What the microphone system reads samples from."""

    sample_rate: float

    def read(self, n: int) -> np.ndarray: ...

    def close(self) -> None: ...


SOUNDDEVICE_HELP = ("pip install sounddevice (or pip install 'mimictouch_drake[audio]'); it "
                    "also needs the PortAudio library (Debian/Ubuntu: apt-get install libportaudio2)")


def _sounddevice():
    try:
        import sounddevice
    except ImportError as e:
        raise RuntimeError(f"contact microphone: the 'sounddevice' package is not installed "
                           f"({e}); {SOUNDDEVICE_HELP}") from None
    except OSError as e:  # sounddevice is there, PortAudio is not
        raise RuntimeError(f"contact microphone: sounddevice cannot load PortAudio ({e}); "
                           "apt-get install libportaudio2") from None
    return sounddevice


class SoundDeviceAudio:
    """An audio input device through `sounddevice` (PortAudio), one channel of it."""

    def __init__(self, device: str = "", *, sample_rate: float = 44100.0, channel: int = 0,
                 buffer_seconds: float = 2.0):
        sd = _sounddevice()
        text = str(device)
        target = int(text) if text.isdigit() else (text or None)
        self.name = f"audio input '{text or 'default'}'"
        self.sample_rate = float(sample_rate)
        try:
            info = sd.query_devices(target, kind="input")
        except Exception as e:  # ValueError (no such device) or PortAudioError
            try:
                inputs = [f"{i}: {d['name']}" for i, d in enumerate(sd.query_devices())
                          if d["max_input_channels"] > 0]
            except Exception:  # noqa: BLE001 (listing is only a hint)
                inputs = []
            raise RuntimeError(
                f"contact microphone: no audio input device '{text or 'default'}' ({e}); "
                f"available inputs: {inputs or 'none'}; plug the microphone's interface in and "
                "set hardware.microphone.device to an index or a name fragment") from None
        if channel >= info["max_input_channels"]:
            raise RuntimeError(f"contact microphone: '{info['name']}' has "
                               f"{info['max_input_channels']} input channels; "
                               f"hardware.microphone.channel {channel} is not one of them")
        self._channel = channel
        self._lock = threading.Lock()
        self._blocks = collections.deque()
        self._queued = 0
        self._capacity = int(buffer_seconds * sample_rate)
        self.dropped = 0  # samples lost because nobody read them in time
        try:
            self._stream = sd.InputStream(device=target, channels=channel + 1,
                                          samplerate=self.sample_rate, dtype="float32",
                                          callback=self._callback)
            self._stream.start()
        except Exception as e:
            raise RuntimeError(f"contact microphone: cannot open '{info['name']}' at "
                               f"{sample_rate} Hz ({e}); check hardware.microphone."
                               "device_sample_rate against the rates it supports") from None

    def _callback(self, indata, frames, time_info, status):
        block = np.array(indata[:, self._channel], dtype=np.float32)
        with self._lock:
            self._blocks.append(block)
            self._queued += len(block)
            while self._queued > self._capacity:
                self._queued -= len(self._blocks[0])
                self.dropped += len(self._blocks.popleft())

    def read(self, n: int) -> np.ndarray:
        with self._lock:
            blocks, self._blocks, self._queued = list(self._blocks), collections.deque(), 0
        return np.concatenate(blocks) if blocks else np.zeros(0, dtype=np.float32)

    def close(self) -> None:
        self._stream.stop()
        self._stream.close()


class WavFileAudio:
    """A recorded WAV file, replayed n samples per read, at the file's own rate."""

    def __init__(self, path: Path | str, *, channel: int = 0):
        self.name = f"WAV '{path}'"
        if not Path(path).is_file():
            raise RuntimeError(f"audio replay: no WAV file '{path}' "
                               "(hardware.microphone.device with source: wav)")
        try:
            rate, data = wavfile.read(str(path))
        except ValueError as e:
            raise RuntimeError(f"audio replay: '{path}' is not a readable WAV file ({e})") from None
        if data.ndim == 1:
            data = data[:, None]
        if channel >= data.shape[1]:
            raise RuntimeError(f"audio replay: '{path}' has {data.shape[1]} channels; "
                               f"hardware.microphone.channel {channel} is not one of them")
        x = data[:, channel]
        if x.dtype == np.uint8:  # 8-bit WAV is unsigned, centred on 128
            x = (x.astype(np.float64) - 128.0) / 128.0
        elif np.issubdtype(x.dtype, np.integer):
            x = x.astype(np.float64) / -float(np.iinfo(x.dtype).min)
        self.sample_rate = float(rate)
        self._samples = np.asarray(x, dtype=np.float32)
        self._next = 0

    def read(self, n: int) -> np.ndarray:
        out = self._samples[self._next:self._next + max(int(n), 0)]
        self._next += len(out)
        return out

    def close(self) -> None:
        pass


class AudioQueue:
    """In-process audio (the bench's simulated microphone): `put` samples, `read` them all."""

    name = "audio queue"

    def __init__(self, sample_rate: float):
        self.sample_rate = float(sample_rate)
        self._blocks = collections.deque()
        self._lock = threading.Lock()

    def put(self, samples: np.ndarray) -> None:
        with self._lock:
            self._blocks.append(np.array(samples, dtype=np.float32).ravel())

    def read(self, n: int) -> np.ndarray:
        with self._lock:
            blocks, self._blocks = list(self._blocks), collections.deque()
        return np.concatenate(blocks) if blocks else np.zeros(0, dtype=np.float32)

    def close(self) -> None:
        pass


def OpenAudioSource(config: MicrophoneSourceConfig) -> AudioSource:
    """The audio source a MicrophoneSourceConfig names."""
    if config.source == "device":
        return SoundDeviceAudio(config.device, sample_rate=config.device_sample_rate,
                                channel=config.channel)
    if config.source == "wav":
        return WavFileAudio(config.device, channel=config.channel)
    raise ValueError(f"hardware.microphone.source: unknown source '{config.source}'")


@dataclass(frozen=True)
class ResamplerState:
    zi: np.ndarray  # the anti-aliasing filter's state
    last: float  # the last (filtered) input sample
    phase: float  # where the next output sample falls, in input samples after `last`


class StreamResampler:
    """Streaming rate conversion: a low-pass below both Nyquist rates (8th-order Butterworth at
    0.45 of the lower rate, when downsampling), then linear interpolation. The state is a value
    (ResamplerState), so it can live in Drake state."""

    def __init__(self, rate_in: float, rate_out: float):
        if not (rate_in > 0 and rate_out > 0):
            raise ValueError(f"StreamResampler: rates must be > 0 Hz, got {rate_in}, {rate_out}")
        self.rate_in, self.rate_out = float(rate_in), float(rate_out)
        self._step = self.rate_in / self.rate_out
        self._sos = (signal.butter(8, 0.45 * rate_out, fs=rate_in, output="sos")
                     if rate_out < rate_in else None)

    @property
    def identity(self) -> bool:
        return self.rate_in == self.rate_out

    def initial_state(self) -> ResamplerState:
        zi = np.zeros((0, 2)) if self._sos is None else np.zeros((self._sos.shape[0], 2))
        return ResamplerState(zi=zi, last=0.0, phase=1.0)

    def step(self, x: np.ndarray, state: ResamplerState) -> tuple[np.ndarray, ResamplerState]:
        """(output samples, new state) for the next input samples `x`."""
        x = np.asarray(x, dtype=np.float64)
        if self.identity or len(x) == 0:
            return x.astype(np.float32), state
        zi = state.zi
        if self._sos is not None:
            x, zi = signal.sosfilt(self._sos, x, zi=zi)
        xp = np.concatenate(([state.last], x))  # xp[0] is the previous chunk's last sample
        count = max(0, math.floor((len(xp) - 1 - state.phase) / self._step + 1e-9) + 1)
        positions = state.phase + self._step * np.arange(count)
        y = np.interp(positions, np.arange(len(xp)), xp)
        phase = state.phase + self._step * count - (len(xp) - 1)
        return y.astype(np.float32), ResamplerState(zi=zi, last=float(xp[-1]), phase=phase)
