"""The demonstration dataset: aligned 15 Hz trajectories in one HDF5 file (schema version 2).

The names other code uses, in one place: `Trajectory` (data/trajectory.py), `write_dataset` and
`append_trajectories` (data/dataset_writing.py), `read_dataset` and `read_successful`
(data/dataset_reading.py),
`dataset_info`, `demo_seeds` and `verify_dataset` (data/dataset_info.py), `DatasetError` and the schema's vocabularies (data/schema.py,
whose docstring documents every group, dataset and attribute of the file).

What X_WE means for a human demonstration (and why a robot policy can use it as its end-effector
pose): the tracked fingertip frame E of the human hand sits where the robot's `panda_ee` frame sits
on the Panda hand, between the two pads' centres, z pointing along the fingers, and the peg is held
at the same `X_EP` in both hands (`mimictouch_drake.panda.X_EP`); see `demos/human/station.py`.
"""

from mimictouch_drake.data.dataset_info import dataset_info, demo_seeds, verify_dataset
from mimictouch_drake.data.dataset_reading import read_dataset, read_successful
from mimictouch_drake.data.dataset_writing import append_trajectories, write_dataset
from mimictouch_drake.data.schema import OUTCOMES, PHASES, SOURCES, DatasetError
from mimictouch_drake.data.trajectory import Trajectory

__all__ = ["OUTCOMES", "PHASES", "SOURCES", "DatasetError", "Trajectory", "append_trajectories",
           "dataset_info", "demo_seeds", "read_dataset", "read_successful", "verify_dataset",
           "write_dataset"]
