"""The indexed layout (data/schema.py): aligned tactile frames and audio windows stored as indices
into the raw streams. Finding indices that reproduce a trajectory's arrays, and gathering the arrays
back from them when reading."""

from __future__ import annotations

import h5py
import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from mimictouch_drake.data.raw_streams import RawStreams
from mimictouch_drake.data.schema import (AUDIO_INDEX, AUDIO_WINDOW_ATTR, TACTILE_INDEX,
                                          TIME_TOLERANCE, DatasetError, read_array, read_attr)
from mimictouch_drake.data.trajectory import Trajectory


def tactile_frames(traj: Trajectory) -> np.ndarray | None:
    """The raw frame index of every sample (the latest frame at or before `time`, as the alignment
    picks it), or None where there is no raw stream or the indices do not reproduce `tactile`."""
    raw = traj.raw
    if raw is None or len(raw.tactile_times) == 0:
        return None
    times = np.asarray(raw.tactile_times, np.float64)
    index = np.searchsorted(times, traj.time + TIME_TOLERANCE, side="right") - 1
    index = np.clip(index, 0, len(times) - 1).astype(np.int64)
    images = raw.tactile_images
    if images.shape[1:] != traj.tactile.shape[1:] or not np.array_equal(images[index], traj.tactile):
        return None
    return index


def audio_ends(traj: Trajectory) -> np.ndarray | None:
    """The raw audio sample index (exclusive) where every sample's window ends, or None where there is
    no raw stream or the windows `raw.audio[end - Wa:end]` do not reproduce `audio`."""
    raw = traj.raw
    if raw is None:
        return None
    audio = np.asarray(raw.audio, np.float32)  # as `raw/audio` stores it
    S, Wa = len(audio), traj.audio.shape[1]
    if S < Wa:
        return None
    end = np.floor((traj.time + TIME_TOLERANCE - float(raw.audio_start_time))
                   * float(raw.audio_rate)).astype(np.int64) + 1
    end = np.clip(end, Wa, S)
    if not np.array_equal(sliding_window_view(audio, Wa)[end - Wa], traj.audio):
        return None
    return end


def _raw_dataset(group: h5py.Group, name: str, field_name: str, where: str) -> h5py.Dataset:
    """`raw/<name>`, which the index dataset `field_name` refers to."""
    if "raw" not in group or not isinstance(group["raw"], h5py.Group):
        raise DatasetError(f"{where}: {field_name}: refers to raw/{name}, but the trajectory has no "
                           "raw group")
    g = group["raw"]
    if name not in g or not isinstance(g[name], h5py.Dataset):
        raise DatasetError(f"{where}: {field_name}: refers to raw/{name}, which is missing")
    return g[name]


def _read_index(group: h5py.Group, name: str, where: str, T: int, low: int, high: int,
                what: str) -> np.ndarray:
    """The (T,) integer index dataset `name`, every value in [low, high]."""
    index = read_array(group, name, where)
    if index.dtype.kind not in "iu":
        raise DatasetError(f"{where}: {name}: expected integer indices, got dtype {index.dtype}")
    if index.shape != (T,):
        raise DatasetError(f"{where}: {name}: expected shape ({T},) for {T} samples, got {index.shape}")
    index = index.astype(np.int64)
    bad = (index < low) | (index > high)
    if bad.any():
        k = int(np.argmax(bad))
        raise DatasetError(f"{where}: {name}: index {int(index[k])} at sample {k} is out of range "
                           f"{low} .. {high} ({what})")
    return index


def _read_slice(dataset: h5py.Dataset, selection, name: str, where: str) -> np.ndarray:
    try:
        return dataset[selection]
    except (OSError, ValueError, KeyError, RuntimeError, TypeError) as e:
        raise DatasetError(f"{where}: {name}: unreadable (truncated or corrupt?): {e}") from None


def read_tactile(group: h5py.Group, where: str, T: int, version: int,
                  raw: RawStreams | None) -> np.ndarray:
    """The aligned (T,H,W,3) images: stored in full, or gathered from raw/tactile_images (from `raw`
    where it was read already, otherwise only the frames that are referenced)."""
    if "tactile" in group or version < 2 or TACTILE_INDEX not in group:
        return read_array(group, "tactile", where)
    images = _raw_dataset(group, "tactile_images", TACTILE_INDEX, where)
    if images.ndim != 4:
        raise DatasetError(f"{where}: raw: tactile_images: expected (M, H, W, 3), got {images.shape}")
    M = images.shape[0]
    index = _read_index(group, TACTILE_INDEX, where, T, 0, M - 1,
                        f"raw/tactile_images has {M} frames")
    if raw is not None:
        return np.ascontiguousarray(raw.tactile_images[index])
    unique, inverse = np.unique(index, return_inverse=True)
    if unique[-1] - unique[0] + 1 == len(unique):  # contiguous: one slice reads the same chunks
        frames = _read_slice(images, np.s_[int(unique[0]):int(unique[-1]) + 1],
                             "raw/tactile_images", where)
    else:
        frames = _read_slice(images, unique, "raw/tactile_images", where)  # increasing, as h5py needs
    return np.ascontiguousarray(frames[inverse.reshape(-1)])


def read_audio(group: h5py.Group, where: str, T: int, version: int,
                raw: RawStreams | None) -> np.ndarray:
    """The aligned (T,Wa) windows: stored in full, or cut from raw/audio (from `raw` where it was read
    already, otherwise only the span from the first window's start to the last one's end)."""
    if "audio" in group or version < 2 or AUDIO_INDEX not in group:
        return read_array(group, "audio", where)
    Wa = read_attr(group, AUDIO_WINDOW_ATTR, where)
    if isinstance(Wa, bool) or not isinstance(Wa, int) or Wa < 1:
        raise DatasetError(f"{where}: {AUDIO_WINDOW_ATTR}: expected a positive number of samples, "
                           f"got {Wa!r}")
    audio = _raw_dataset(group, "audio", AUDIO_INDEX, where)
    if audio.ndim != 1:
        raise DatasetError(f"{where}: raw: audio: expected one channel (S,), got {audio.shape}")
    S = audio.shape[0]
    end = _read_index(group, AUDIO_INDEX, where, T, Wa, S,
                      f"windows of {Wa} samples ending in raw/audio's {S} samples")
    if raw is not None:
        samples, first = np.asarray(raw.audio, np.float32), 0
    else:
        first = int(end.min()) - Wa
        samples = _read_slice(audio, np.s_[first:int(end.max())], "raw/audio", where)
    if samples.dtype != np.float32:
        raise DatasetError(f"{where}: raw: audio: expected dtype float32, got {samples.dtype}")
    return np.ascontiguousarray(sliding_window_view(samples, Wa)[end - Wa - first])
