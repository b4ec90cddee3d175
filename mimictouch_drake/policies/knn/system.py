"""KnnPolicy: the offline kNN policy at the policy rate, and MakeKnnPolicy with its encoders."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from pydrake.common.value import Value
from pydrake.math import RigidTransform
from pydrake.systems.framework import Diagram, LeafSystem

from mimictouch_drake.actions import ACTION_SIZE
from mimictouch_drake.policies.knn.library import DemoLibrary
from mimictouch_drake.validation import RequirePolicyRate

if TYPE_CHECKING:
    from mimictouch_drake.learning.encoders import Encoders


class KnnPolicy(LeafSystem):
    """Every `1 / rate` seconds, looks the observation (y_T, y_A, X_WE) up in a DemoLibrary and holds
    the predicted action and the chosen neighbours' serial numbers (nearest first) until the next
    step, in discrete state. Before the first step the action is zeros and the serials are -1.

    .. pydrake_system::

        name: KnnPolicy
        input_ports:
        - y_T
        - y_A
        - X_WE
        output_ports:
        - action
        - neighbor_serials
    """

    def __init__(self, library: DemoLibrary, *, rate: float = 15.0):
        super().__init__()
        if not isinstance(library, DemoLibrary):
            raise ValueError(f"KnnPolicy: expected a DemoLibrary, got {type(library).__name__}")
        RequirePolicyRate("KnnPolicy", library.rate_hz, rate, learned="the library holds",
                          fix="build the library from")
        self._library = library
        dims = library.dims
        self._y_T = self.DeclareVectorInputPort("y_T", dims["tactile"])
        self._y_A = self.DeclareVectorInputPort("y_A", dims["audio"])
        self._X_WE = self.DeclareAbstractInputPort("X_WE", Value(RigidTransform()))
        self._action = self.DeclareDiscreteState(ACTION_SIZE)
        self._serials = self.DeclareDiscreteState(np.full(library.k, -1.0))
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / rate, 0.0, self._step)
        self.DeclareStateOutputPort("action", self._action)
        self.DeclareStateOutputPort("neighbor_serials", self._serials)

    def _initialize(self, context, state):
        state.get_mutable_vector(self._action).set_value(np.zeros(ACTION_SIZE))
        state.get_mutable_vector(self._serials).set_value(np.full(self._library.k, -1.0))

    def _step(self, context, state):
        action, serials, _ = self._library.query(
            self._y_T.Eval(context), self._y_A.Eval(context),
            self._X_WE.Eval(context).GetAsMatrix4())
        state.get_mutable_vector(self._action).set_value(action)
        state.get_mutable_vector(self._serials).set_value(serials.astype(float))


def MakeKnnPolicy(library: DemoLibrary, encoders: Encoders, *, rate: float = 15.0) -> Diagram:
    """The encoders and the KnnPolicy as one Diagram, usable as `MakeController`'s policy.

    Inputs `X_WE`, `tactile.image` (ImageRgb8U), `audio.window` (22,050 samples); outputs `action`,
    `neighbor_serials` and the embeddings `y_T` and `y_A` (for a residual policy). Raises ValueError naming both identities when the library was built with
    other encoders."""
    from mimictouch_drake.policies.with_encoders import WithEncoders

    library.check_encoders(encoders)
    return WithEncoders(KnnPolicy(library, rate=rate), encoders, name="knn_policy",
                        export_embeddings=True)
