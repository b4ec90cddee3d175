"""The success function of an insertion episode: one definition for every later evaluation."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from pydrake.math import RigidTransform

# The peg is still "in the grasp" while it sits within these of where it was grasped, relative to E.
GRASP_TRANSLATION_TOLERANCE = 0.010  # m
GRASP_ROTATION_TOLERANCE = np.radians(15.0)  # rad


@dataclass
class InsertionOutcome:
    success: bool
    peg_depth_m: float  # peg bottom below the rim, along the hole axis (negative: above)
    lateral_offset_m: float  # peg bottom from the hole axis
    in_grasp: bool
    actions: int

    def asdict(self) -> dict:
        return asdict(self)


def EvaluateInsertion(*, X_WF: RigidTransform, p_WB: np.ndarray, X_EP: RigidTransform,
                      X_EP_grasped: RigidTransform, hole_radius: float, success_depth: float,
                      actions: int, max_actions: int) -> InsertionOutcome:
    """Success: the peg's bottom B at least `success_depth` below the rim, inside the hole
    (within `hole_radius` of its axis), the peg still in the grasp, within `max_actions` actions.

    X_WF is the hole frame (rim centre, +z out of the hole); X_EP the peg's pose in the
    end-effector frame now and X_EP_grasped where it was grasped.
    """
    p_FB = X_WF.inverse() @ np.asarray(p_WB, dtype=float)
    depth = float(-p_FB[2])
    lateral = float(np.linalg.norm(p_FB[:2]))
    moved = X_EP_grasped.inverse() @ X_EP
    in_grasp = bool(np.linalg.norm(moved.translation()) <= GRASP_TRANSLATION_TOLERANCE
                    and moved.rotation().ToAngleAxis().angle() <= GRASP_ROTATION_TOLERANCE)
    success = bool(depth >= success_depth and lateral <= hole_radius and in_grasp
                   and actions <= max_actions)
    return InsertionOutcome(success, depth, lateral, in_grasp, int(actions))
