"""The tracking camera's view of the fingertip (the paper's RealSense and ArUco marker): the true
fingertip poses brought into the camera frame, with noise and occasional outliers."""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from mimictouch_drake.data.raw_streams import RawStreams
from mimictouch_drake.demos.human.config import HumanDemoConfig


def to_camera_frame(streams: RawStreams, X_WC: RigidTransform, rng: np.random.Generator,
                    config: HumanDemoConfig) -> tuple[RawStreams, np.ndarray]:
    """The fingertip poses as the camera sees them: X_CE with noise and occasional outliers.
    Returns (streams in the camera frame, indices of the outliers)."""
    X_CW = X_WC.inverse().GetAsMatrix4()
    poses = np.einsum("ij,njk->nik", X_CW, streams.poses)
    n = len(poses)
    poses[:, :3, 3] += rng.normal(0, config.pose_noise, (n, 3))
    for k in range(n):
        rv = rng.normal(0, np.radians(config.rotation_noise_deg), 3)
        poses[k, :3, :3] = RotationMatrix(RollPitchYaw(rv)).matrix() @ poses[k, :3, :3]
    outliers = np.flatnonzero(rng.uniform(size=n) < config.outlier_probability)
    for k in outliers:
        direction = rng.normal(size=3)
        poses[k, :3, 3] += config.outlier_size * rng.uniform(0.7, 1.5) * direction / np.linalg.norm(direction)
    out = RawStreams(pose_times=streams.pose_times.copy(), poses=poses,
                     tactile_times=streams.tactile_times, tactile_images=streams.tactile_images,
                     audio=streams.audio, audio_rate=streams.audio_rate,
                     audio_start_time=streams.audio_start_time)
    return out, outliers
