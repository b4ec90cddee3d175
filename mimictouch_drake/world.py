"""The task's world: the fixtures and pegs, where the hole is, and where the robot starts.

`FIXTURES` describes each fixture model (its hole's radius and depth, the peg it is used with);
`FixtureConfig` and `StartConfig` are the scenario's `fixture` and `start` sections;
`FixturePose` and `StartPose` turn them into poses, and `ComputeStartState` into the arm's start
configuration. Everything here is geometry: no diagram is built.
"""

from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from mimictouch_drake import MODELS_DIR
from mimictouch_drake.panda import (GraspFingerPosition, MakeArmControlPlant, RobotConfig,
                                    SolveArmConfiguration)
from mimictouch_drake.validation import require, require_vector


@dataclass(frozen=True)
class FixtureInfo:
    """What the rest of the code needs to know about one fixture model."""

    sdf: str  # path below models/
    hole_radius: float  # m, radius of the opening the peg must enter (pocket half-width)
    hole_depth: float  # m, from the rim to the bottom
    peg: str  # the peg this fixture is used with


# The hole frame of each model has its origin at the centre of the opening on the rim plane,
# +z out of the hole. Radii and depths are the paper's appendix figures.
FIXTURES: dict[str, FixtureInfo] = {
    "hole": FixtureInfo("fixtures/hole.sdf", 0.020, 0.040, "cylinder"),
    "two_stage": FixtureInfo("fixtures/two_stage.sdf", 0.020, 0.050, "cylinder"),
    "threaded_hole": FixtureInfo("fixtures/threaded_hole.sdf", 0.010, 0.025, "threaded"),
    "packing_rigid": FixtureInfo("fixtures/packing_rigid.sdf", 0.0225, 0.040, "cylinder"),
    "packing_soft": FixtureInfo("fixtures/packing_soft.sdf", 0.0225, 0.040, "cylinder"),
}

PEGS = ("cylinder", "threaded")
# The paper's Shift setting moves the hole 8 mm in each of four directions; these are the named
# scenarios of diagrams/insertion.yaml for them (`Shift` is the +x case).
SHIFT_SCENARIOS = {"+x": "Shift", "-x": "ShiftMinusX", "+y": "ShiftPlusY", "-y": "ShiftMinusY"}

# The peg models, by name, and the table the fixtures stand on.
PEG_SDF = {"cylinder": MODELS_DIR / "pegs" / "peg.sdf",
           "threaded": MODELS_DIR / "pegs" / "peg_threaded.sdf"}
X_W_TABLE = RigidTransform([0.4, 0.0, -0.025])


@dataclass
class FixtureConfig:
    # Fixture model: one of FIXTURES (hole, two_stage, threaded_hole, packing_rigid, packing_soft).
    name: str = "hole"
    # Position of the hole frame (centre of the opening on the rim) in world, m.
    translation: list[float] = field(default_factory=lambda: [0.55, 0.0, 0.05])
    # Orientation of the hole frame in world, roll-pitch-yaw in degrees (tilted holes).
    rpy_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    # Success: the peg's bottom at least this far below the rim, m (the paper: 30 mm).
    success_depth: float = 0.030

    def validate(self, name: str = "fixture") -> None:
        require(self.name in FIXTURES, f"{name}.name",
                 f"unknown fixture '{self.name}'; expected one of {sorted(FIXTURES)}")
        require_vector(self.translation, 3, f"{name}.translation")
        require_vector(self.rpy_deg, 3, f"{name}.rpy_deg")
        depth = FIXTURES[self.name].hole_depth
        require(0 < self.success_depth <= depth, f"{name}.success_depth",
                 f"must be in (0, {depth}] m for fixture '{self.name}', got {self.success_depth}")


@dataclass
class StartConfig:
    # Nominal start pose of the end-effector frame E (between the pads), in world, m.
    translation: list[float] = field(default_factory=lambda: [0.50, 0.0, 0.22])
    # Nominal start orientation of E, roll-pitch-yaw in degrees (180, 0, 0: pointing down).
    rpy_deg: list[float] = field(default_factory=lambda: [180.0, 0.0, 0.0])
    # Uniform randomization of the start translation, +/- m per world axis.
    translation_range: list[float] = field(default_factory=lambda: [0.02, 0.02, 0.01])
    # Uniform randomization of the start orientation, +/- degrees per roll-pitch-yaw angle.
    rpy_range_deg: list[float] = field(default_factory=lambda: [2.0, 2.0, 5.0])
    # Seed of the start-pose randomization; the same seed gives the same start.
    seed: int = 0

    def validate(self, name: str = "start") -> None:
        require_vector(self.translation, 3, f"{name}.translation")
        require_vector(self.rpy_deg, 3, f"{name}.rpy_deg")
        require_vector(self.translation_range, 3, f"{name}.translation_range")
        require_vector(self.rpy_range_deg, 3, f"{name}.rpy_range_deg")
        require(all(x >= 0 for x in self.translation_range + self.rpy_range_deg),
                 f"{name}.translation_range/rpy_range_deg", "ranges must be >= 0")
        require(self.seed >= 0, f"{name}.seed", f"must be >= 0, got {self.seed}")


def FixturePose(fixture: FixtureConfig) -> RigidTransform:
    """X_WF: the hole frame (rim centre, +z out of the hole) in world."""
    return RigidTransform(RollPitchYaw(np.radians(fixture.rpy_deg)), fixture.translation)


def StartPose(start: StartConfig) -> RigidTransform:
    """The randomized start pose of E; the same seed always gives the same pose."""
    rng = np.random.default_rng(start.seed)
    dp = rng.uniform(-1, 1, 3) * np.asarray(start.translation_range)
    drpy = rng.uniform(-1, 1, 3) * np.radians(start.rpy_range_deg)
    return RigidTransform(RollPitchYaw(np.radians(start.rpy_deg) + drpy),
                          np.asarray(start.translation) + dp)


@dataclass
class StartState:
    """The station's initial configuration: E's pose, the arm's joints, each finger's joint."""

    X_WE: RigidTransform
    q_arm: np.ndarray
    finger_q: float


def ComputeStartState(start: StartConfig, robot: RobotConfig) -> StartState:
    """The start pose drawn from `start`, and the arm configuration that reaches it."""
    X_WE = StartPose(start)
    q = SolveArmConfiguration(MakeArmControlPlant(model=robot.model), X_WE, robot.nominal_q)
    return StartState(X_WE=X_WE, q_arm=q, finger_q=GraspFingerPosition())
