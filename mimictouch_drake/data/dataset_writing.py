"""Writing a dataset atomically, and appending to one without losing what it held."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterable
from pathlib import Path

import h5py
import numpy as np

from mimictouch_drake.data.dataset_reading import open_dataset
from mimictouch_drake.data.indexed_layout import audio_ends, tactile_frames
from mimictouch_drake.data.schema import (AUDIO_INDEX, AUDIO_WINDOW_ATTR, FORMAT, SCHEMA_VERSION,
                                          TACTILE_INDEX, DatasetError, trajectory_name)
from mimictouch_drake.data.trajectory import Trajectory


def _write_trajectory(group: h5py.Group, traj: Trajectory) -> None:
    group.create_dataset("time", data=traj.time)
    group.create_dataset("X_WE", data=traj.X_WE)
    tactile_frame, audio_end = tactile_frames(traj), audio_ends(traj)
    if tactile_frame is None:
        group.create_dataset("tactile", data=traj.tactile, chunks=(1,) + traj.tactile.shape[1:],
                             compression="gzip", compression_opts=4, shuffle=True)
    else:
        group.create_dataset(TACTILE_INDEX, data=tactile_frame)
    if audio_end is None:
        group.create_dataset("audio", data=traj.audio, chunks=(1, traj.audio.shape[1]),
                             compression="lzf", shuffle=True)
    else:
        group.create_dataset(AUDIO_INDEX, data=audio_end)
        group.attrs[AUDIO_WINDOW_ATTR] = np.int64(traj.audio.shape[1])
    group.create_dataset("action", data=traj.action)
    group.create_dataset("serial", data=traj.serial)
    group.create_dataset("phase", data=traj.phase)
    group.create_dataset("calibration", data=traj.calibration)
    group.attrs["source"] = traj.source
    group.attrs["outcome"] = traj.outcome
    group.attrs["scenario"] = traj.scenario
    group.attrs["seed"] = np.int64(traj.seed)
    group.attrs["rate_hz"] = np.float64(traj.rate_hz)
    group.attrs["audio_rate_hz"] = np.float64(traj.audio_rate_hz)
    if traj.raw is not None:
        raw = group.create_group("raw")
        r = traj.raw
        raw.create_dataset("pose_times", data=np.asarray(r.pose_times, np.float64))
        raw.create_dataset("poses", data=np.asarray(r.poses, np.float64))
        raw.create_dataset("tactile_times", data=np.asarray(r.tactile_times, np.float64))
        images = r.tactile_images
        raw.create_dataset("tactile_images", data=images,
                           chunks=(1,) + images.shape[1:] if len(images) else None,
                           compression="gzip", compression_opts=4, shuffle=True)
        raw.create_dataset("audio", data=np.asarray(r.audio, np.float32),
                           chunks=(min(len(r.audio), 1 << 16),) if len(r.audio) else None,
                           compression="lzf", shuffle=True)
        raw.attrs["audio_rate"] = np.float64(r.audio_rate)
        raw.attrs["audio_start_time"] = np.float64(r.audio_start_time)


def _validated(trajectories, what: str) -> list[Trajectory]:
    trajectories = list(trajectories)
    for i, traj in enumerate(trajectories):
        if not isinstance(traj, Trajectory):
            raise DatasetError(f"{what}: trajectory {i}: expected a Trajectory, got "
                               f"{type(traj).__name__}")
        traj.validate(f"{what}: trajectory {i}")
    return trajectories


def _temporary_beside(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    return Path(tmp)


def _commit(tmp: Path, path: Path) -> None:
    with open(tmp, "rb+") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)


def write_dataset(path: str | Path, trajectories: Iterable[Trajectory]) -> Path:
    """Writes `trajectories` as a new dataset at `path` (atomically, replacing any file there)."""
    path = Path(path)
    trajectories = _validated(trajectories, str(path))
    tmp = _temporary_beside(path)
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = FORMAT
            f.attrs["schema_version"] = np.int64(SCHEMA_VERSION)
            group = f.create_group("trajectories")
            for i, traj in enumerate(trajectories):
                _write_trajectory(group.create_group(trajectory_name(i)), traj)
        _commit(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def append_trajectories(path: str | Path, trajectories: Iterable[Trajectory]) -> Path:
    """Adds `trajectories` after the ones in `path` (creating it if missing).

    The old file is checked (format, version, numbering), copied into a temporary file beside it, the
    new trajectories are written into the copy, and the copy is renamed over the old file. An
    exception at any point leaves the old file untouched."""
    path = Path(path)
    if not path.exists():
        return write_dataset(path, trajectories)
    trajectories = _validated(trajectories, str(path))
    with open_dataset(path) as f:
        start = len(f["trajectories"])
    tmp = _temporary_beside(path)
    try:
        shutil.copyfile(path, tmp)
        with h5py.File(tmp, "r+") as f:
            # A version 1 file's trajectories are version 2 trajectories in the full layout.
            f.attrs["schema_version"] = np.int64(SCHEMA_VERSION)
            group = f["trajectories"]
            for i, traj in enumerate(trajectories):
                _write_trajectory(group.create_group(trajectory_name(start + i)), traj)
        _commit(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path
