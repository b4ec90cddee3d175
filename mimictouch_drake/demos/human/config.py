"""HumanDemoConfig: the simulated person (grip, arm impedance, sight, manner, mix of demo kinds) and
the camera that tracks their fingertip, for one human demonstration."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw


@dataclass
class HumanDemoConfig:
    # Grip force of the person's precision grip, N (people hold such a peg with about 8-15 N).
    grip_force: float = 10.0
    # Arm impedance of the hand, per chain joint: translation N/m, rotation N m/rad.
    kp: list[float] = field(default_factory=lambda: [400.0, 400.0, 400.0, 4.0, 4.0, 4.0])
    kd: list[float] = field(default_factory=lambda: [25.0, 25.0, 25.0, 0.08, 0.08, 0.08])
    # The person's control rate, Hz.
    control_rate: float = 60.0
    # How well the person sees the hole: Gaussian noise per horizontal axis, m.
    hole_noise: float = 0.0015
    # Start pose randomization around the scenario's start, +/- m per axis and +/- degrees.
    start_translation_range: list[float] = field(default_factory=lambda: [0.03, 0.03, 0.02])
    start_rpy_range_deg: list[float] = field(default_factory=lambda: [3.0, 3.0, 15.0])
    # Chances that a demo is sub-optimal (wanders on the way, a little slower; it still succeeds)
    # or meant to fail (careless: skips the sliding; quitter: gives up after a short slide), drawn
    # per seed; the rest are nominal. Nominal demos fail too, now and then (2 of 20 on Default in
    # seeds 0-29: the slide jams), so the failed share comes out a little above failure_share.
    suboptimal_share: float = 0.0
    failure_share: float = 0.0
    # Feed zeros instead of the pad force: the person cannot feel contact.
    blank_touch: bool = False
    # Longest demonstration, s; it ends earlier, 0.2 s after the person is done or gives up.
    duration: float = 7.0
    # The person gives up (lifts the peg away) after this long without getting it in, s: 100
    # actions at 15 Hz (6.7 s) is the most a usable demo may take, so there is no point going on.
    give_up_time: float = 6.5
    # The tracking camera: its pose in world (xyz m, rpy degrees), noise and outliers.
    camera_translation: list[float] = field(default_factory=lambda: [0.55, -0.45, 0.35])
    camera_rpy_deg: list[float] = field(default_factory=lambda: [-125.0, 0.0, 0.0])
    pose_rate: float = 60.0
    pose_noise: float = 0.4e-3  # m per axis
    rotation_noise_deg: float = 0.3
    outlier_probability: float = 0.02
    outlier_size: float = 0.03  # m, typical jump of an outlier

    def validate(self) -> None:
        for name in ("suboptimal_share", "failure_share"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"HumanDemoConfig.{name}: must be in [0, 1], got {getattr(self, name)}")
        if not self.suboptimal_share + self.failure_share <= 1:
            raise ValueError("HumanDemoConfig: suboptimal_share + failure_share must be <= 1, got "
                             f"{self.suboptimal_share} + {self.failure_share}")
        if not 0 < self.grip_force <= 30:
            raise ValueError(f"HumanDemoConfig.grip_force: must be in (0, 30] N, got {self.grip_force}")
        if not 0 < self.give_up_time < self.duration:
            raise ValueError(f"HumanDemoConfig.give_up_time: must be in (0, duration = "
                             f"{self.duration}) s, got {self.give_up_time}")
        if len(self.kp) != 6 or len(self.kd) != 6:
            raise ValueError("HumanDemoConfig.kp/kd: expected 6 gains each")

    @property
    def X_WC(self) -> RigidTransform:
        return RigidTransform(RollPitchYaw(np.radians(self.camera_rpy_deg)), self.camera_translation)

