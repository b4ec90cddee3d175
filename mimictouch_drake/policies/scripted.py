"""ScriptedInsertion: approach, descend and insert with delta-pose actions, guided by pose only.

A stand-in for the learned policies: it drives the same `action` port at the policy rate. It
believes the hole is where it is told (its scenario's `script` section: the Default pose unless
told otherwise, e.g. the fixture's true pose by `eval.generalization.TruePoseScript`) and never
looks at touch, so it fails whenever the hole is not where it believes.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import Value
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem

from mimictouch_drake.actions import (ACTION_SIZE, ApplyDeltaPose, ClampDeltaPose, DeltaPoseBetween,
                                      PoseToVector, VectorToPose)

APPROACH, INSERT, HOLD = 0, 1, 2


class ScriptedInsertion(LeafSystem):
    """Plans from the measured start pose and outputs one bounded delta-pose action per step.

    Phases: APPROACH moves the peg, held along the believed hole axis, above the believed hole
    with its bottom `approach_clearance` above the rim (along the axis); INSERT moves along the
    axis into the hole until the peg's bottom is `insert_depth` below the rim; HOLD outputs zero
    actions. The hole frame is `hole_translation` and `hole_rotation` (upright when None), +z out
    of the hole. The plan is integrated in the same
    way the PoseTargetIntegrator integrates actions, so it knows where it has commanded the arm.

    The output is the action computed at the last policy step (a zero-order hold).

    .. pydrake_system::

        name: ScriptedInsertion
        input_ports:
        - X_WE
        output_ports:
        - action
        - phase
    """

    def __init__(self, *, rate: float, hole_translation: np.ndarray, peg_bottom_offset: float,
                 approach_clearance: float, approach_step: float, insert_step: float,
                 rotation_step: float, insert_depth: float,
                 R_WE_target: RotationMatrix | None = None,
                 hole_rotation: RotationMatrix | None = None):
        super().__init__()
        if rate <= 0:
            raise ValueError(f"ScriptedInsertion: rate must be > 0 Hz, got {rate}")
        R_WF = hole_rotation if hole_rotation is not None else RotationMatrix()
        # E's z points into the hole (down, for an upright hole), about the hole's own axis.
        R = (R_WE_target if R_WE_target is not None
             else R_WF @ RotationMatrix.MakeXRotation(np.pi))
        p_hole = np.asarray(hole_translation, dtype=float)
        z_F = R_WF.matrix()[:, 2]  # the hole axis, out of the hole
        # E sits peg_bottom_offset above the peg's bottom along E's z (which points into the hole).
        above = p_hole + (approach_clearance + peg_bottom_offset) * z_F
        inserted = p_hole + (peg_bottom_offset - insert_depth) * z_F
        self._targets = {APPROACH: RigidTransform(R, above), INSERT: RigidTransform(R, inserted)}
        self._steps = {APPROACH: approach_step, INSERT: insert_step}
        self._rotation_step = rotation_step
        self._measured = self.DeclareAbstractInputPort("X_WE", Value(RigidTransform()))
        self._plan = self.DeclareDiscreteState(7)
        self._phase = self.DeclareDiscreteState(1)
        self._action = self.DeclareDiscreteState(ACTION_SIZE)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / rate, 0.0, self._step)
        self.DeclareStateOutputPort("action", self._action)
        self.DeclareStateOutputPort("phase", self._phase)

    def _initialize(self, context, state):
        state.get_mutable_vector(self._plan).set_value(
            PoseToVector(self._measured.Eval(context)))
        state.get_mutable_vector(self._phase).set_value([APPROACH])
        state.get_mutable_vector(self._action).set_value(np.zeros(ACTION_SIZE))

    def _step(self, context, state):
        X_plan = VectorToPose(context.get_discrete_state(self._plan).value())
        phase = int(context.get_discrete_state(self._phase).value()[0])
        action = np.zeros(ACTION_SIZE)
        if phase != HOLD:
            full = DeltaPoseBetween(X_plan, self._targets[phase])
            action = ClampDeltaPose(full, self._steps[phase], self._rotation_step)
            X_plan = ApplyDeltaPose(X_plan, action)
            if np.allclose(action, full):
                phase += 1
        state.get_mutable_vector(self._plan).set_value(PoseToVector(X_plan))
        state.get_mutable_vector(self._phase).set_value([phase])
        state.get_mutable_vector(self._action).set_value(action)
