"""Differential IK for the arm: Drake's DifferentialInverseKinematicsIntegrator, configured."""

from __future__ import annotations

import numpy as np
from pydrake.multibody.inverse_kinematics import (DifferentialInverseKinematicsIntegrator,
                                                  DifferentialInverseKinematicsParameters)

from mimictouch_drake.panda import EE_FRAME, MakeArmControlPlant, RobotConfig

# Keep commands this far inside the published position limits (rad), and below this share of
# the published velocity limits, so the driver's tracking error never reaches a limit.
POSITION_MARGIN = 0.05
VELOCITY_SHARE = 0.8


def MakeDifferentialIK(*, robot: RobotConfig, max_translational_speed: float,
                       max_angular_speed: float) -> DifferentialInverseKinematicsIntegrator:
    """Integrates the joint velocities that move E towards X_AE_desired, within the limits.

    Runs on its own arm-only control plant (`robot.model`) at `robot.command_period`, pulled
    towards `robot.nominal_q`; E's speed is limited to `max_translational_speed` (m/s) and
    `max_angular_speed` (rad/s). Its positions start from the measured arm state
    (`robot_state` input) at initialization.
    """
    plant = MakeArmControlPlant(model=robot.model)
    params = DifferentialInverseKinematicsParameters(plant.num_positions(), plant.num_velocities())
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    params.set_joint_position_limits((lower + POSITION_MARGIN, upper - POSITION_MARGIN))
    v_max = VELOCITY_SHARE * plant.GetVelocityUpperLimits()
    params.set_joint_velocity_limits((-v_max, v_max))
    params.set_nominal_joint_position(np.asarray(robot.nominal_q))
    params.set_end_effector_translational_velocity_limits(
        [-max_translational_speed] * 3, [max_translational_speed] * 3)
    params.set_end_effector_angular_speed_limit(max_angular_speed)
    ik = DifferentialInverseKinematicsIntegrator(
        plant, plant.world_frame(), plant.GetFrameByName(EE_FRAME), robot.command_period, params)
    ik.set_name("differential_ik")
    ik.control_plant = plant  # keeps the plant alive as long as the system
    return ik
