"""PayloadGravityCompensation: the joint torques that hold up a payload carried by the hand."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from pydrake.multibody.tree import Frame, JacobianWrtVariable
from pydrake.systems.framework import LeafSystem

if TYPE_CHECKING:
    from pydrake.multibody.plant import MultibodyPlant


class PayloadGravityCompensation(LeafSystem):
    """tau = -J_v(p)^T m g for a point mass `mass` (kg) at `p_EP` (m) in the end-effector frame E,
    the feedforward with which the Panda's controller carries a configured load (libfranka's
    `setLoad`), so that the payload's weight does not bend the compliant joint impedance.

    The torque is recomputed every `period` seconds from the measured arm state (held in discrete
    state between updates, zero before the first), with the arm-only `control_plant` whose frame
    `frame_E` is E and whose gravity field gives g.

    .. pydrake_system::

        name: PayloadGravityCompensation
        input_ports:
        - arm_state
        output_ports:
        - tau
    """

    def __init__(self, *, control_plant: MultibodyPlant, frame_E: Frame, mass: float,
                 p_EP: np.ndarray, period: float):
        super().__init__()
        if not mass >= 0:
            raise ValueError(f"PayloadGravityCompensation: mass must be >= 0 kg, got {mass}")
        if not period > 0:
            raise ValueError(f"PayloadGravityCompensation: period must be > 0 s, got {period}")
        self._plant = control_plant
        self._plant_context = control_plant.CreateDefaultContext()
        self._frame_E = frame_E
        self._p_EP = np.asarray(p_EP, dtype=float).reshape(3)
        self._weight = mass * control_plant.gravity_field().gravity_vector()
        n = control_plant.num_positions()
        self._state = self.DeclareVectorInputPort("arm_state", 2 * n)
        self._tau = self.DeclareDiscreteState(n)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareStateOutputPort("tau", self._tau)

    def _update(self, context, state):
        n = self._plant.num_positions()
        self._plant.SetPositions(self._plant_context, self._state.Eval(context)[:n])
        world = self._plant.world_frame()
        J = self._plant.CalcJacobianTranslationalVelocity(
            self._plant_context, JacobianWrtVariable.kV, self._frame_E, self._p_EP, world, world)
        state.get_mutable_vector(self._tau).set_value(-J.T @ self._weight)
