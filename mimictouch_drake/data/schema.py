"""The demonstration dataset's HDF5 schema: its constants, its error, and how fields are read.

The public entry point is `mimictouch_drake.data.dataset`; the trajectory and its validation live in
`data/trajectory.py`, writing in `data/dataset_writing.py`, reading in `data/dataset_reading.py`,
the indexed layout in `data/indexed_layout.py`, the summary in `data/dataset_info.py`.

Schema (version 2)
------------------
One HDF5 file per dataset. File attributes:

    format          "mimictouch_drake.dataset"
    schema_version  2 (int); version 1 files (below) are still read

Group ``trajectories/`` holds one group per trajectory, named with six digits from ``000000`` in
order. Each trajectory group has T aligned samples:

    time         (T,)        float64  s, sample times on the 1/rate_hz grid (spacing 1/rate_hz)
    X_WE         (T, 4, 4)   float64  fingertip / end-effector pose in the robot base frame W, after
                                      calibration (homogeneous, rotation orthonormal, det +1); a
                                      human's fingertip frame E is the robot's `panda_ee` (between
                                      the pads, the peg held at the same X_EP: data/dataset.py)
    action       (T, 6)      float64  [dx dy dz droll dpitch dyaw] from sample k to k+1 as
                                      `mimictouch_drake.actions.DeltaPoseBetween` gives it; the last
                                      row is zeros
    serial       (T,)        int64    0 .. T-1
    phase        (T,)        int8     ground-truth contact phase, -1 unknown, 0 no contact, 1 touching
                                      the rim, 2 sliding, 3 inserted
    calibration  (4, 4)      float64  X_robot_camera used to bring camera poses into the robot frame
                                      (identity where poses came from the robot or a simulator)

and attributes ``source`` ("human" | "spacemouse" | "handguided" | "robot"), ``outcome`` ("success" |
"failure" | "suboptimal"), ``scenario`` (str), ``seed`` (int64), ``rate_hz`` (float64, 15.0 for human
demonstrations, 5.0 is what the teleoperation baselines record at), ``audio_rate_hz`` (float64).

An optional subgroup ``raw/`` keeps the streams the trajectory was aligned from (see
`mimictouch_drake.data.raw_streams.RawStreams`): datasets ``pose_times`` (N,), ``poses`` (N,4,4),
``tactile_times`` (M,), ``tactile_images`` (M,H,W,3) uint8 (gzip, chunked by frame), ``audio`` (S,)
float32 (lzf, chunks of 65536 samples) and attributes ``audio_rate`` and ``audio_start_time``.

The aligned tactile images and audio windows (`Trajectory.tactile` (T,H,W,3) uint8, the latest frame
at or before `time`, and `Trajectory.audio` (T,Wa) float32, the window ending at `time`, Wa = 22050
for 0.5 s at 44.1 kHz) are stored in one of two layouts, chosen per field:

* indexed (only with ``raw/``, and only where the indices reproduce the aligned array exactly, which
  the writer checks with `np.array_equal` before writing): each raw frame and audio sample is stored
  once, in ``raw/``, and the trajectory group holds

      tactile_frame  (T,)  int64  index into raw/tactile_images: tactile[k] = tactile_images[i_k]
      audio_end      (T,)  int64  sample index into raw/audio where window k ends (exclusive):
                                  audio[k] = raw/audio[audio_end[k] - Wa : audio_end[k]]

  with the window length as the group attribute ``audio_window_samples`` (int64, Wa). Both indices
  must be in range (0 <= i_k < M, Wa <= audio_end[k] <= S).
* full (a trajectory without ``raw/``, or one whose arrays the indices do not reproduce):

      tactile  (T, H, W, 3)  uint8    gzip, one chunk per sample
      audio    (T, Wa)       float32  lzf, one chunk per sample

  exactly as in version 1.

Reading reconstructs the arrays, so `Trajectory` always has `tactile` and `audio` in memory; with
`load_raw=False` only the referenced frames (sorted unique indices) and the audio span the windows
cover are read, and `raw` is None.

Version 1 is version 2 with the full layout only (no ``tactile_frame``, ``audio_end`` or
``audio_window_samples``); appending to a version 1 file rewrites its ``schema_version`` as 2, its
old trajectories being valid version 2 trajectories in the full layout.

Writing is atomic (a temporary file beside the target, then a rename); appending copies the old file
into the temporary first, so an exception midway leaves the old file as it was. Reading validates the
format string, the schema version and every field of every trajectory; errors are `DatasetError`s that
name the file, the trajectory and the field.
"""


from __future__ import annotations

from typing import Any

import h5py
import numpy as np

SCHEMA_VERSION = 2
READABLE_VERSIONS = (1, 2)
FORMAT = "mimictouch_drake.dataset"
SOURCES = ("human", "spacemouse", "handguided", "robot")
OUTCOMES = ("success", "failure", "suboptimal")
PHASES = {-1: "unknown", 0: "no contact", 1: "touching the rim", 2: "sliding", 3: "inserted"}
ARRAY_FIELDS = ("time", "X_WE", "tactile", "audio", "action", "serial", "phase")
ATTR_FIELDS = ("source", "outcome", "scenario", "seed", "rate_hz", "audio_rate_hz")
RAW_ARRAYS = ("pose_times", "poses", "tactile_times", "tactile_images", "audio")

# Where a trajectory group keeps the aligned tactile images and audio windows in the indexed layout.
TACTILE_INDEX, AUDIO_INDEX, AUDIO_WINDOW_ATTR = "tactile_frame", "audio_end", "audio_window_samples"

# How closely a stored action must reproduce the next pose (m and rad), and how closely sample times
# must sit on the 1/rate_hz grid (s).
ACTION_TOLERANCE = 1e-6
TIME_TOLERANCE = 1e-9


class DatasetError(ValueError):
    """A dataset file or trajectory is malformed; the message names the file, trajectory and field."""



def trajectory_name(i: int) -> str:
    return f"{i:06d}"


def read_array(group: h5py.Group, name: str, where: str) -> np.ndarray:
    if name not in group or not isinstance(group[name], h5py.Dataset):
        raise DatasetError(f"{where}: {name}: missing")
    try:
        return group[name][()]
    except (OSError, ValueError, KeyError, RuntimeError) as e:
        raise DatasetError(f"{where}: {name}: unreadable (truncated or corrupt?): {e}") from None


def read_attr(group: h5py.Group, name: str, where: str) -> Any:
    if name not in group.attrs:
        raise DatasetError(f"{where}: {name}: missing attribute")
    value = group.attrs[name]
    if isinstance(value, bytes):
        value = value.decode()
    if isinstance(value, np.generic):
        value = value.item()
    return value
