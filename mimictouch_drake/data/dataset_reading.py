"""Reading a dataset: the file's format, version and numbering checked, every trajectory validated."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import h5py
import numpy as np

from mimictouch_drake.data.indexed_layout import read_audio, read_tactile
from mimictouch_drake.data.raw_streams import RawStreams
from mimictouch_drake.data.schema import (ARRAY_FIELDS, ATTR_FIELDS, AUDIO_INDEX, FORMAT,
                                          RAW_ARRAYS, READABLE_VERSIONS, TACTILE_INDEX,
                                          DatasetError, read_array, read_attr, trajectory_name)
from mimictouch_drake.data.trajectory import Trajectory
from mimictouch_drake.files import CheckFormat


def open_dataset(path: Path) -> h5py.File:
    if not path.exists():
        raise DatasetError(f"{path}: no such dataset file")
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise DatasetError(f"{path}: not a readable HDF5 dataset (truncated or corrupt?): {e}") from None
    try:
        CheckFormat(path, f.attrs.get("format"), f.attrs.get("schema_version"), format=FORMAT,
                    versions=READABLE_VERSIONS, error=DatasetError)
        if "trajectories" not in f or not isinstance(f["trajectories"], h5py.Group):
            raise DatasetError(f"{path}: trajectories: missing group")
        names = sorted(f["trajectories"].keys())
        expected = [trajectory_name(i) for i in range(len(names))]
        if names != expected:
            raise DatasetError(f"{path}: trajectories: expected groups {expected[:3]}... numbered "
                               f"from 000000 without gaps, got {names[:5]}")
    except BaseException:
        f.close()
        raise
    return f


def _read_trajectory(group: h5py.Group, where: str, load_raw: bool, version: int) -> Trajectory:
    names = [n for n in ARRAY_FIELDS + ("calibration",) if n not in ("tactile", "audio")]
    arrays = {name: read_array(group, name, where) for name in names}
    attrs = {name: read_attr(group, name, where) for name in ATTR_FIELDS}
    raw = None
    if load_raw and "raw" in group:
        g = group["raw"]
        r = {name: read_array(g, name, f"{where}: raw") for name in RAW_ARRAYS}
        raw = RawStreams(**r, audio_rate=float(read_attr(g, "audio_rate", f"{where}: raw")),
                         audio_start_time=float(read_attr(g, "audio_start_time", f"{where}: raw")))
    if arrays["time"].ndim != 1:
        raise DatasetError(f"{where}: time: expected a 1-D float64 array, got {arrays['time'].shape}")
    T = len(arrays["time"])
    # Sample counts as stored, so that an index dataset of the wrong length is named as such.
    lengths = {name: (a.shape[0] if a.ndim else None) for name, a in arrays.items()
               if name in ARRAY_FIELDS}
    for name in (TACTILE_INDEX, AUDIO_INDEX):
        if version >= 2 and name in group and isinstance(group[name], h5py.Dataset) \
                and {TACTILE_INDEX: "tactile", AUDIO_INDEX: "audio"}[name] not in group:
            lengths[name] = group[name].shape[0] if group[name].ndim else None
    if len(set(lengths.values())) > 1:
        majority = Counter(lengths.values()).most_common(1)[0][0]
        odd = [name for name, n in lengths.items() if n != majority]
        raise DatasetError(f"{where}: {odd[0]}: has {lengths[odd[0]]} samples where the other fields "
                           f"have {majority} (lengths {lengths})")
    arrays["tactile"] = read_tactile(group, where, T, version, raw)
    arrays["audio"] = read_audio(group, where, T, version, raw)
    traj = Trajectory(**arrays, **attrs, raw=raw)
    traj.validate(where)
    return traj


def file_version(f: h5py.File) -> int:
    version = f.attrs["schema_version"]
    return int(version.item() if isinstance(version, np.generic) else version)


def read_dataset(path: str | Path, *, load_raw: bool = True) -> list[Trajectory]:
    """Reads and validates every trajectory; `load_raw=False` leaves `raw` as None."""
    path = Path(path)
    with open_dataset(path) as f:
        group = f["trajectories"]
        version = file_version(f)
        return [_read_trajectory(group[name], f"{path}: trajectory {name}", load_raw, version)
                for name in sorted(group.keys())]


def read_successful(path: str | Path) -> tuple[list[int], list[Trajectory], int]:
    """(dataset indices, trajectories, number of trajectories in the file) of the trajectories
    whose outcome is "success", without raw streams: what a kNN library is built from and what
    offline MSE is measured on. A ValueError names the file when none succeeded."""
    trajectories = read_dataset(path, load_raw=False)
    good = [(i, t) for i, t in enumerate(trajectories) if t.outcome == "success"]
    if not good:
        raise ValueError(f"{path}: none of its {len(trajectories)} trajectories has outcome "
                         "'success'")
    return [i for i, _ in good], [t for _, t in good], len(trajectories)
