"""Writing a dataset atomically, and appending to one without losing what it held.

Every non-empty array is stored with HDF5's Fletcher-32 checksum filter, so a read of corrupted
bytes fails (naming the trajectory and the field: `schema.read_array`) instead of returning them;
`dataset_info.verify_dataset` reads everything to check a whole file. Files are written into a
hidden temporary file beside the target (`.NAME.PID.*.tmp`) and renamed over it; a temporary file
is removed when its write fails, and one left by a writer that was killed (its process gone) is
removed by the next write beside it.
"""

from __future__ import annotations

import os
import re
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


def _create(group: h5py.Group, name: str, data, **options) -> None:
    """A dataset with the Fletcher-32 checksum (which needs chunks: HDF5 picks them unless given);
    an empty array holds nothing to protect."""
    data = np.asarray(data)
    if data.size:
        options["fletcher32"] = True
    group.create_dataset(name, data=data, **options)


def _write_trajectory(group: h5py.Group, traj: Trajectory) -> None:
    _create(group, "time", data=traj.time)
    _create(group, "X_WE", data=traj.X_WE)
    tactile_frame, audio_end = tactile_frames(traj), audio_ends(traj)
    if tactile_frame is None:
        _create(group, "tactile", data=traj.tactile, chunks=(1,) + traj.tactile.shape[1:],
                compression="gzip", compression_opts=4, shuffle=True)
    else:
        _create(group, TACTILE_INDEX, data=tactile_frame)
    if audio_end is None:
        _create(group, "audio", data=traj.audio, chunks=(1, traj.audio.shape[1]),
                compression="lzf", shuffle=True)
    else:
        _create(group, AUDIO_INDEX, data=audio_end)
        group.attrs[AUDIO_WINDOW_ATTR] = np.int64(traj.audio.shape[1])
    _create(group, "action", data=traj.action)
    _create(group, "serial", data=traj.serial)
    _create(group, "phase", data=traj.phase)
    _create(group, "calibration", data=traj.calibration)
    group.attrs["source"] = traj.source
    group.attrs["outcome"] = traj.outcome
    group.attrs["scenario"] = traj.scenario
    group.attrs["seed"] = np.int64(traj.seed)
    group.attrs["rate_hz"] = np.float64(traj.rate_hz)
    group.attrs["audio_rate_hz"] = np.float64(traj.audio_rate_hz)
    if traj.raw is not None:
        raw = group.create_group("raw")
        r = traj.raw
        _create(raw, "pose_times", data=np.asarray(r.pose_times, np.float64))
        _create(raw, "poses", data=np.asarray(r.poses, np.float64))
        _create(raw, "tactile_times", data=np.asarray(r.tactile_times, np.float64))
        images = r.tactile_images
        _create(raw, "tactile_images", data=images,
                chunks=(1,) + images.shape[1:] if len(images) else None,
                compression="gzip", compression_opts=4, shuffle=True)
        _create(raw, "audio", data=np.asarray(r.audio, np.float32),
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


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def remove_stale_temporaries(path: Path) -> list[Path]:
    """Removes the temporary files that writers of `path` left when they were killed (their
    process is gone); returns them."""
    pattern = re.compile(rf"^\.{re.escape(path.name)}\.(\d+)\..*\.tmp$")
    removed = []
    for candidate in path.parent.glob(f".{path.name}.*.tmp"):
        match = pattern.match(candidate.name)
        if match and not _alive(int(match.group(1))):
            candidate.unlink(missing_ok=True)
            removed.append(candidate)
    return removed


def _temporary_beside(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.{os.getpid()}.",
                               suffix=".tmp")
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
