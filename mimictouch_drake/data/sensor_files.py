"""Files a person can look at and listen to: tactile PNGs, a contact sheet, WAV, a spectrogram."""

from __future__ import annotations

import io
from pathlib import Path

import cv2
import numpy as np
import scipy.io.wavfile
import scipy.signal

from mimictouch_drake.data.raw_streams import RawStreams
from mimictouch_drake.files import WriteAtomically


def _write_png(path: Path, rgb: np.ndarray) -> None:
    ok, data = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise RuntimeError(f"{path}: PNG encoding failed")
    WriteAtomically(path, data.tobytes())


def ContactSheet(images: np.ndarray, times: np.ndarray, *, columns: int = 8,
                 scale: float = 0.5) -> np.ndarray:
    """All frames as a grid of labelled thumbnails (RGB uint8)."""
    if len(images) == 0:
        raise ValueError("contact sheet: no tactile frames")
    h, w = int(images.shape[1] * scale), int(images.shape[2] * scale)
    rows = -(-len(images) // columns)
    sheet = np.full((rows * (h + 4) + 4, columns * (w + 4) + 4, 3), 255, np.uint8)
    for i, (image, t) in enumerate(zip(images, times)):
        r, c = divmod(i, columns)
        thumb = np.ascontiguousarray(cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA))
        cv2.putText(thumb, f"{t:.2f}s", (3, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1)
        y, x = 4 + r * (h + 4), 4 + c * (w + 4)
        sheet[y:y + h, x:x + w] = thumb
    return sheet


def Spectrogram(audio: np.ndarray, rate: float, *,
                size: tuple[int, int] = (900, 320)) -> np.ndarray:
    """A log-magnitude spectrogram image (RGB uint8), low frequencies at the bottom."""
    if len(audio) < 1024:
        raise ValueError("spectrogram: fewer than 1024 audio samples")
    f, t, S = scipy.signal.spectrogram(audio, fs=rate, nperseg=1024, noverlap=768)
    db = 10 * np.log10(S + 1e-20)
    top = db.max()
    db = np.clip((db - (top - 80.0)) / 80.0, 0, 1)  # 80 dB of range
    image = cv2.applyColorMap((255 * db[::-1]).astype(np.uint8), cv2.COLORMAP_INFERNO)
    image = cv2.resize(image, size, interpolation=cv2.INTER_LINEAR)
    label = f"0-{f[-1] / 1000:.1f} kHz, {t[-1]:.1f} s, 80 dB range"
    cv2.putText(image, label, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1)
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def SaveSensorFiles(streams: RawStreams, out_dir: str | Path) -> list[Path]:
    """Writes tactile/frame_NNNN.png, tactile_contact_sheet.png, microphone.wav (44.1 kHz),
    microphone_spectrogram.png and streams.npz into `out_dir`; returns the paths."""
    out = Path(out_dir)
    written = []
    for i, image in enumerate(streams.tactile_images):
        path = out / "tactile" / f"frame_{i:04d}.png"
        _write_png(path, image)
        written.append(path)
    path = out / "tactile_contact_sheet.png"
    _write_png(path, ContactSheet(streams.tactile_images, streams.tactile_times))
    written.append(path)
    buffer = io.BytesIO()
    scipy.io.wavfile.write(buffer, int(round(streams.audio_rate)), streams.audio.astype(np.float32))
    path = out / "microphone.wav"
    WriteAtomically(path, buffer.getvalue())
    written.append(path)
    path = out / "microphone_spectrogram.png"
    _write_png(path, Spectrogram(streams.audio, streams.audio_rate))
    written.append(path)
    written.append(streams.save(out / "streams.npz"))
    return written
