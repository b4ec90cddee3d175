"""The simulated human demonstration (MimicTouch section 3.1), from the run to the Trajectory.

`collect_human_demo(scenario, seed, config)` runs one demonstration (demos/human/episode.py, the
diagram in demos/human/station.py, the person in demos/human/demonstrator.py and
demos/human/strategy.py) and returns the raw streams in the camera frame (demos/human/camera_tracking.py)
and an info dict; `process_human_demo` runs the paper's processing (hand-eye calibration, transform
to the robot frame, outlier removal and low-pass, alignment to 15 Hz) to a Trajectory with source
"human". Its X_WE is the tracked fingertip frame E in the robot base frame, the frame the robot's
`ee.X_WE` reports (see demos/human/station.py for how E and the peg relate in both hands), off by
the calibration's error (each demo draws its own six grips: a median of 0.5 mm and 0.06 degrees,
at most 1.1 mm and 0.12 degrees over seeds 0-29).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from mimictouch_drake.data.raw_streams import RawStreams
from mimictouch_drake.demos.human.camera_tracking import to_camera_frame
from mimictouch_drake.demos.human.config import HumanDemoConfig
from mimictouch_drake.demos.human.episode import HumanDemoEpisode
from mimictouch_drake.scenario import Scenario

if TYPE_CHECKING:
    from mimictouch_drake.data.trajectory import Trajectory

__all__ = ["HumanDemoConfig", "HumanDemoEpisode", "collect_human_demo", "process_human_demo"]


def collect_human_demo(scenario: Scenario, seed: int,
                       config: HumanDemoConfig | None = None) -> tuple[RawStreams, dict]:
    """Runs one demonstration. Returns (RawStreams with poses X_CE in the camera frame, info):
    info holds success, outcome ("success" | "suboptimal" | "failure"), kind, sim and wall time,
    the ground-truth contact phases and their times, the camera pose X_WC (4x4) and the indices
    of the tracking outliers."""
    config = config or HumanDemoConfig()
    result = HumanDemoEpisode(scenario, seed, config).run()
    rng = np.random.default_rng([seed, 7])
    camera_streams, outliers = to_camera_frame(result.pop("streams_world"), config.X_WC, rng, config)
    result["X_WC"] = config.X_WC.GetAsMatrix4()
    result["outliers"] = outliers
    result["seed"] = int(seed)
    return camera_streams, result


def process_human_demo(raw_camera: RawStreams, info: dict, *, scenario_name: str,
                       pose_cutoff_hz: float = 6.0, calibration_seed: int | None = None
                       ) -> tuple[Trajectory, np.ndarray]:
    """The paper's processing of one recording to a Trajectory (source "human"): the hand-eye
    calibration simulated from six grips (demos/calibration.py), the poses brought into the robot
    frame, IQR outlier removal and a zero-phase low-pass (demos/filtering.py), then alignment to
    15 Hz with the ground-truth phases (demos/alignment.py). Returns (trajectory, X_RC)."""
    from mimictouch_drake.demos.alignment import make_trajectory
    from mimictouch_drake.demos.calibration import hand_eye_calibration, simulate_calibration_poses
    from mimictouch_drake.demos.filtering import filter_poses

    seed = info["seed"] if calibration_seed is None else calibration_seed
    robot, camera = simulate_calibration_poses(info["X_WC"], rng=np.random.default_rng([seed, 11]))
    X_RC = hand_eye_calibration(robot, camera, X_EH=np.eye(4))
    poses_R = np.einsum("ij,njk->nik", X_RC, raw_camera.poses)
    filtered = filter_poses(poses_R, rate_hz=float(1.0 / np.median(np.diff(raw_camera.pose_times))),
                            cutoff_hz=pose_cutoff_hz)
    raw_R = RawStreams(pose_times=raw_camera.pose_times, poses=filtered,
                       tactile_times=raw_camera.tactile_times,
                       tactile_images=raw_camera.tactile_images, audio=raw_camera.audio,
                       audio_rate=raw_camera.audio_rate, audio_start_time=raw_camera.audio_start_time)
    traj = make_trajectory(raw_R, source="human", outcome=info["outcome"], scenario=scenario_name,
                           seed=info["seed"], calibration=X_RC, phases=info["phases"],
                           phase_times=info["phase_times"])
    return traj, X_RC
