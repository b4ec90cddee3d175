"""EndEffectorPose: the pose of the end-effector frame E from the plant's body poses."""

from __future__ import annotations

from typing import TYPE_CHECKING

from pydrake.common.value import Value
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

if TYPE_CHECKING:
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import RigidBody


class EndEffectorPose(LeafSystem):
    """X_WE = X_WB * X_BE for a body B of the plant and a fixed offset X_BE.

    .. pydrake_system::

        name: EndEffectorPose
        input_ports:
        - body_poses
        output_ports:
        - X_WE
    """

    def __init__(self, *, plant: MultibodyPlant, body: RigidBody, X_BE: RigidTransform):
        super().__init__()
        self._index = int(body.index())
        self._X_BE = RigidTransform(X_BE)
        self._poses = self.DeclareAbstractInputPort(
            "body_poses", plant.get_body_poses_output_port().Allocate())
        self.DeclareAbstractOutputPort("X_WE", lambda: Value(RigidTransform()), self._calc)

    def _calc(self, context, output):
        X_WB = self._poses.Eval(context)[self._index]
        output.set_value(X_WB @ self._X_BE)
