"""ForwardKinematicsPose: the pose of a frame from measured joint positions (no plant state)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from pydrake.common.value import Value
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

if TYPE_CHECKING:
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import Frame


class ForwardKinematicsPose(LeafSystem):
    """X_WE of `frame` on `control_plant` with its positions set to the `q` input.

    The hardware station's `ee.X_WE`: the measured joint positions through the same kinematics
    (the arm-only control plant of differential IK) that the simulated station's plant has.

    .. pydrake_system::

        name: ForwardKinematicsPose
        input_ports:
        - q
        output_ports:
        - X_WE
    """

    def __init__(self, *, control_plant: MultibodyPlant, frame: Frame):
        super().__init__()
        self._plant = control_plant
        self._plant_context = control_plant.CreateDefaultContext()
        self._frame = frame
        self._q = self.DeclareVectorInputPort("q", control_plant.num_positions())
        self.DeclareAbstractOutputPort("X_WE", lambda: Value(RigidTransform()), self._calc)

    def _calc(self, context, output):
        self._plant.SetPositions(self._plant_context, self._q.Eval(context))
        output.set_value(self._frame.CalcPoseInWorld(self._plant_context))
