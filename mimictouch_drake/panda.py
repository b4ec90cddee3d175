"""The Panda model: loading it, its end-effector frame, the arm-only control plant, start-pose IK."""

import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import FixedOffsetFrame, ModelInstanceIndex
from pydrake.solvers import Solve

from mimictouch_drake import MODELS_DIR
from mimictouch_drake.validation import require, require_vector

ARM_URDF = MODELS_DIR / "panda" / "panda_arm.urdf"
HAND_URDF = MODELS_DIR / "panda" / "panda_hand.urdf"
OFFICIAL_ARM_URL = "package://drake_models/franka_description/urdf/panda_arm.urdf"

ARM_JOINTS = [f"panda_joint{i}" for i in range(1, 8)]
FINGER_JOINTS = ["panda_finger_joint1", "panda_finger_joint2"]
FINGER_BODIES = ["panda_leftfinger", "panda_rightfinger"]
HAND_BODY = "panda_hand"
TACTILE_PAD_FRAME = "tactile_pad"  # on the left finger: the GelSight gel's surface centre
PAD_THICKNESS = 0.004  # m, finger joint position minus pad surface offset from the centre plane

# The hand on the flange, as Franka mounts it; the end-effector frame E between the pads' centres,
# with the hand's axes (z along the approach, fingers moving along +/- y).
X_8H = RigidTransform(RotationMatrix.MakeZRotation(-np.pi / 4), [0.0, 0.0, 0.0])
X_HE = RigidTransform([0.0, 0.0, 0.0584 + 0.045])
X_8E = X_8H @ X_HE
EE_FRAME = "panda_ee"

# Peg in the grasp: its top flush with the top edge of the pads (20.8 mm long), its axis along
# E's z, its own z pointing back up the hand (so `peg_bottom` is the far end).
PAD_HALF_LENGTH = 0.0104
PEG_HALF_HEIGHT = 0.04
X_EP = RigidTransform(RotationMatrix.MakeXRotation(np.pi),
                      [0.0, 0.0, PEG_HALF_HEIGHT - PAD_HALF_LENGTH])
PEG_BOTTOM_IN_PEG = {"cylinder": 0.04, "threaded": 0.06}  # distance below the peg body origin
PEG_RADIUS = 0.0175
GRASP_SQUEEZE = 2e-4  # m, initial penetration of each pad into the peg


@dataclass
class RobotConfig:
    # Panda model: "bundled" (models/panda, offline) or "drake_models" (needs a network).
    model: str = "bundled"
    # Joint configuration the start-pose IK starts from and is pulled towards, rad.
    nominal_q: list[float] = field(
        default_factory=lambda: [0.0, 0.1, 0.0, -2.3, 0.0, 2.4, 0.785])
    # Joint stiffness of the position driver, N m/rad: a compliant joint impedance (the Panda takes
    # user stiffnesses), about 300-440 N/m at the peg's bottom near the hole, like the simulated
    # human hand's 400 N/m. Demonstrated actions then press about as hard on the robot as they did
    # in the hand; with libfranka's default [3000, 3000, 3000, 2500, 2500, 2000, 2000] (about
    # 6,000 N/m) a few millimetres of lead press tens of newtons, and on Shift the rim's friction
    # held the peg's bottom while the arm slid on and turned the peg in the grasp (kNN 0/8).
    kp: list[float] = field(
        default_factory=lambda: [200.0, 200.0, 200.0, 200.0, 60.0, 40.0, 15.0])
    # Joint damping of the position driver, N m s/rad.
    kd: list[float] = field(
        default_factory=lambda: [20.0, 20.0, 20.0, 20.0, 5.0, 3.0, 1.0])
    # Grasp force the gripper squeezes the peg with, N (Franka hand: up to 70 N continuous). Near the
    # human's precision grip (10 N), so that the grasp prints on the gel much as the human's grip
    # did (at 40 N the print alone set robot frames 2.5 apart from the human's in embedding space,
    # the human's own frames 0.03, and kNN on Shift scored 0/8), yet firm enough that contact on
    # the rim does not turn the peg in the grasp (at 10 N it did in 6 of 8 Shift rollouts).
    gripper_force: float = 20.0
    # Period of joint position commands (differential IK and driver interpolation), s.
    command_period: float = 0.005

    def validate(self, name: str = "robot") -> None:
        require(self.model in ("bundled", "drake_models"), f"{name}.model",
                 f"expected 'bundled' or 'drake_models', got '{self.model}'")
        require_vector(self.nominal_q, 7, f"{name}.nominal_q")
        require_vector(self.kp, 7, f"{name}.kp")
        require_vector(self.kd, 7, f"{name}.kd")
        require(all(x >= 0 for x in self.kp + self.kd), f"{name}.kp/kd", "gains must be >= 0")
        require(math.isfinite(self.gripper_force) and 0 <= self.gripper_force <= 140,
                 f"{name}.gripper_force",
                 f"must be in [0, 140] N (the Franka hand's maximum), got {self.gripper_force}")
        require(self.command_period > 0, f"{name}.command_period",
                 f"must be > 0 s, got {self.command_period}")


def PegBottomOffset(peg: str) -> float:
    """Distance from E's origin to the peg's bottom along E's z, when held as X_EP."""
    return X_EP.translation()[2] + PEG_BOTTOM_IN_PEG[peg]


def GraspFingerPosition() -> float:
    """Finger joint position (opening of each finger) that touches the peg with the pads."""
    return PEG_RADIUS + PAD_THICKNESS - GRASP_SQUEEZE


def AddPanda(plant: MultibodyPlant, *,
             model: str = "bundled") -> tuple[ModelInstanceIndex, ModelInstanceIndex]:
    """Adds the Panda arm (base welded at the world origin) and our hand on its flange.

    `model` picks the arm: "bundled" (ours, offline) or "drake_models" (Drake's official arm with
    meshes, downloaded at run time). The hand, with the tactile pad, is ours in both.
    Returns the (arm, hand) model instances.
    """
    parser = Parser(plant)
    if model == "bundled":
        (arm,) = parser.AddModels(str(ARM_URDF))
    elif model == "drake_models":
        try:
            (arm,) = parser.AddModels(url=OFFICIAL_ARM_URL)
        except RuntimeError as e:
            raise RuntimeError(
                "robot.model: 'drake_models' downloads Drake's official Panda arm and needs a "
                f"network connection; use robot.model: bundled offline. Drake said: {e}") from None
    else:
        raise ValueError(f"robot.model: expected 'bundled' or 'drake_models', got '{model}'")
    (hand,) = parser.AddModels(str(HAND_URDF))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("panda_link0", arm))
    plant.WeldFrames(plant.GetFrameByName("panda_link8", arm),
                     plant.GetFrameByName(HAND_BODY, hand), X_8H)
    return arm, hand


def MakeArmControlPlant(*, model: str = "bundled") -> MultibodyPlant:
    """A continuous, arm-only plant for differential IK, with the frame E on the flange."""
    plant = MultibodyPlant(time_step=0.0)
    parser = Parser(plant)
    if model == "bundled":
        (arm,) = parser.AddModels(str(ARM_URDF))
    else:
        (arm,) = parser.AddModels(url=OFFICIAL_ARM_URL)
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("panda_link0", arm))
    plant.AddFrame(FixedOffsetFrame(EE_FRAME, plant.GetFrameByName("panda_link8", arm), X_8E))
    plant.Finalize()
    return plant


def SolveArmConfiguration(control_plant: MultibodyPlant, X_WE: RigidTransform,
                          nominal_q: np.ndarray, *, tolerance: float = 1e-5) -> np.ndarray:
    """Joint positions that put E at X_WE, closest to `nominal_q`, within the joint limits."""
    ik = InverseKinematics(control_plant)
    frame_E = control_plant.GetFrameByName(EE_FRAME)
    p = X_WE.translation()
    ik.AddPositionConstraint(frame_E, np.zeros(3), control_plant.world_frame(),
                             p - tolerance, p + tolerance)
    ik.AddOrientationConstraint(frame_E, RotationMatrix(), control_plant.world_frame(),
                                X_WE.rotation(), 1e-4)
    q0 = np.asarray(nominal_q, dtype=float)
    ik.prog().AddQuadraticErrorCost(np.eye(len(q0)), q0, ik.q())
    ik.prog().SetInitialGuess(ik.q(), q0)
    result = Solve(ik.prog())
    if not result.is_success():
        raise RuntimeError(
            f"start pose unreachable: no joint configuration puts the end-effector at "
            f"{np.round(p, 4).tolist()} (check start.translation and start.rpy_deg)")
    return result.GetSolution(ik.q())
