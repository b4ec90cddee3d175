"""OpenLoopPolicy: replays a recorded demonstration's actions, blind (the paper's Openloop
baseline)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from pydrake.common.value import Value
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from mimictouch_drake.actions import ACTION_SIZE

if TYPE_CHECKING:
    from mimictouch_drake.data.trajectory import Trajectory


class OpenLoopPolicy(LeafSystem):
    """Outputs the recorded actions one per policy step, whatever happens, then zeros.

    At policy step k (time k / rate) the held action becomes `actions[k]`, as the kNN policy's
    does, so the pose integrator applies it at the next step; after the last recorded action it
    outputs zeros. The `X_WE` input is there so that it plugs into the controller like any
    policy; it is never read (that is what makes it open loop). The step counter is discrete
    state, so a context reset replays from the start.

    .. pydrake_system::

        name: OpenLoopPolicy
        input_ports:
        - X_WE
        output_ports:
        - action
        - step
    """

    def __init__(self, *, actions: np.ndarray, rate: float = 15.0):
        super().__init__()
        actions = np.asarray(actions, dtype=float)
        if actions.ndim != 2 or actions.shape[1] != ACTION_SIZE or len(actions) == 0:
            raise ValueError(f"OpenLoopPolicy: actions must be a non-empty (T, {ACTION_SIZE}) "
                             f"array, got shape {actions.shape}")
        if not np.all(np.isfinite(actions)):
            raise ValueError("OpenLoopPolicy: actions must be finite")
        if not rate > 0:
            raise ValueError(f"OpenLoopPolicy: rate must be > 0 Hz, got {rate}")
        self._actions = actions.copy()
        self.DeclareAbstractInputPort("X_WE", Value(RigidTransform()))
        self._step = self.DeclareDiscreteState(1)
        self._action = self.DeclareDiscreteState(ACTION_SIZE)
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / rate, 0.0, self._update)
        self.DeclareStateOutputPort("action", self._action)
        self.DeclareStateOutputPort("step", self._step)

    @staticmethod
    def FromTrajectory(trajectory: Trajectory, *, rate: float = 15.0) -> "OpenLoopPolicy":
        """The policy replaying a dataset Trajectory's actions; its samples must be at `rate`
        (one recorded action per policy step), so a 5 Hz teleoperation trajectory is refused."""
        if abs(trajectory.rate_hz - rate) > 1e-9:
            raise ValueError(f"OpenLoopPolicy: the trajectory (scenario '{trajectory.scenario}', "
                             f"seed {trajectory.seed}) is sampled at {trajectory.rate_hz} Hz; the "
                             f"policy runs at {rate} Hz and replays one action per step")
        return OpenLoopPolicy(actions=trajectory.action, rate=rate)

    def _update(self, context, state):
        k = int(context.get_discrete_state(self._step).value()[0])
        action = self._actions[k] if k < len(self._actions) else np.zeros(ACTION_SIZE)
        state.get_mutable_vector(self._action).set_value(action)
        state.get_mutable_vector(self._step).set_value([k + 1])
