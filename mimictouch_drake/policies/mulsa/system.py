"""MulsaPolicy: the MULSA baseline at the policy rate, and MakeMulsaPolicy with its encoders."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from pydrake.common.value import Value
from pydrake.math import RigidTransform
from pydrake.systems.framework import Diagram, LeafSystem

from mimictouch_drake.actions import ACTION_SIZE
from mimictouch_drake.policies.mulsa.predictor import MulsaPredictor
from mimictouch_drake.validation import RequirePolicyRate

if TYPE_CHECKING:
    from mimictouch_drake.learning.encoders import Encoders


class MulsaPolicy(LeafSystem):
    """Every `1 / rate` seconds, runs a trained MULSA network on the observation (y_T, y_A,
    X_WE) and holds the action until the next step, in discrete state. Before the first step the
    action is zeros.

    .. pydrake_system::

        name: MulsaPolicy
        input_ports:
        - y_T
        - y_A
        - X_WE
        output_ports:
        - action
    """

    def __init__(self, predictor: MulsaPredictor, *, rate: float = 15.0):
        super().__init__()
        if not isinstance(predictor, MulsaPredictor):
            raise ValueError(f"MulsaPolicy: expected a MulsaPredictor, got "
                             f"{type(predictor).__name__}")
        RequirePolicyRate("MulsaPolicy", predictor.rate_hz, rate, learned="trained on",
                          fix="train it on")
        self._predictor = predictor
        dims = predictor.dims
        self._y_T = self.DeclareVectorInputPort("y_T", dims["tactile"])
        self._y_A = self.DeclareVectorInputPort("y_A", dims["audio"])
        self._X_WE = self.DeclareAbstractInputPort("X_WE", Value(RigidTransform()))
        self._action = self.DeclareDiscreteState(ACTION_SIZE)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / rate, 0.0, self._step)
        self.DeclareStateOutputPort("action", self._action)

    def _initialize(self, context, state):
        state.get_mutable_vector(self._action).set_value(np.zeros(ACTION_SIZE))

    def _step(self, context, state):
        action = self._predictor.predict(self._y_T.Eval(context), self._y_A.Eval(context),
                                         self._X_WE.Eval(context).GetAsMatrix4())[0]
        state.get_mutable_vector(self._action).set_value(action)


def MakeMulsaPolicy(predictor: MulsaPredictor, encoders: Encoders, *,
                    rate: float = 15.0) -> Diagram:
    """The encoders and the MulsaPolicy as one Diagram, usable as `MakeController`'s policy.

    Inputs `X_WE`, `tactile.image` (ImageRgb8U), `audio.window` (22,050 samples); outputs `action`
    and the embeddings `y_T` and `y_A`. Raises ValueError naming both identities when MULSA was
    trained on other encoders' embeddings."""
    from mimictouch_drake.policies.with_encoders import WithEncoders

    predictor.check_encoders(encoders)
    return WithEncoders(MulsaPolicy(predictor, rate=rate), encoders, name="mulsa_policy",
                        export_embeddings=True)
