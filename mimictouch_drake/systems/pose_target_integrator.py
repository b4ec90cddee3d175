"""PoseTargetIntegrator: turns 15 Hz delta-pose actions into the desired end-effector pose."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.common.value import Value
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem

from mimictouch_drake.actions import ACTION_SIZE, ApplyDeltaPose, PoseToVector, VectorToPose


class PoseTargetIntegrator(LeafSystem):
    """Holds X_WE_desired and moves it by one action per policy step.

    At initialization the target is the measured pose. Every `1 / rate` seconds the current
    action is applied in full with `ApplyDeltaPose` to the target, after the target has been
    pulled back to within `max_lead` (m) and `max_lead_angle` (rad) of the measured pose, so that
    a blocked arm is not driven ever harder into contact (it leads by at most the lead limit plus
    one action); the result's position is clamped to the workspace box. The number of actions applied
    so far is an output too.

    .. pydrake_system::

        name: PoseTargetIntegrator
        input_ports:
        - X_WE_measured
        - action
        output_ports:
        - X_WE_desired
        - action_count
    """

    def __init__(self, *, rate: float, workspace_lower: Sequence[float],
                 workspace_upper: Sequence[float], max_lead: float = np.inf,
                 max_lead_angle: float = np.inf):
        super().__init__()
        if rate <= 0:
            raise ValueError(f"PoseTargetIntegrator: rate must be > 0 Hz, got {rate}")
        self._lower = np.asarray(workspace_lower, dtype=float)
        self._upper = np.asarray(workspace_upper, dtype=float)
        if self._lower.shape != (3,) or self._upper.shape != (3,) or np.any(self._lower >= self._upper):
            raise ValueError("PoseTargetIntegrator: workspace_lower must be below workspace_upper (3 each)")
        if max_lead <= 0 or max_lead_angle <= 0:
            raise ValueError("PoseTargetIntegrator: max_lead and max_lead_angle must be > 0")
        self.period = 1.0 / rate
        self._max_lead = max_lead
        self._max_lead_angle = max_lead_angle
        self._measured = self.DeclareAbstractInputPort("X_WE_measured", Value(RigidTransform()))
        self._action = self.DeclareVectorInputPort("action", ACTION_SIZE)
        self._pose = self.DeclareDiscreteState(PoseToVector(RigidTransform()))
        self._count = self.DeclareDiscreteState(1)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._step)
        self.DeclareAbstractOutputPort(
            "X_WE_desired", lambda: Value(RigidTransform()), self._calc_desired,
            prerequisites_of_calc={self.discrete_state_ticket(self._pose)})
        self.DeclareVectorOutputPort(
            "action_count", 1, lambda context, out: out.SetFromVector(
                context.get_discrete_state(self._count).value()),
            prerequisites_of_calc={self.discrete_state_ticket(self._count)})

    def _clamped(self, X: RigidTransform) -> RigidTransform:
        return RigidTransform(X.rotation(), np.clip(X.translation(), self._lower, self._upper))

    def _near(self, X: RigidTransform, X_measured: RigidTransform) -> RigidTransform:
        """X, pulled back to within the lead limits of X_measured."""
        lead = X.translation() - X_measured.translation()
        distance = np.linalg.norm(lead)
        if distance > self._max_lead:
            lead *= self._max_lead / distance
        R_lead = (X.rotation() @ X_measured.rotation().inverse()).ToAngleAxis()
        angle = min(R_lead.angle(), self._max_lead_angle)
        R = RotationMatrix(AngleAxis(angle, R_lead.axis())) @ X_measured.rotation()
        return RigidTransform(R, X_measured.translation() + lead)

    def _initialize(self, context, state):
        X = self._clamped(self._measured.Eval(context))
        state.get_mutable_vector(self._pose).set_value(PoseToVector(X))
        state.get_mutable_vector(self._count).set_value([0.0])

    def _step(self, context, state):
        X = VectorToPose(context.get_discrete_state(self._pose).value())
        X = self._near(X, self._measured.Eval(context))
        X_new = self._clamped(ApplyDeltaPose(X, self._action.Eval(context)))
        state.get_mutable_vector(self._pose).set_value(PoseToVector(X_new))
        count = context.get_discrete_state(self._count).value()[0]
        state.get_mutable_vector(self._count).set_value([count + 1])

    def _calc_desired(self, context, output):
        output.set_value(VectorToPose(context.get_discrete_state(self._pose).value()))
