"""ResidualPolicy: the residual a_r on top of the offline policy's a_o, at the policy rate.

Timing. On every policy tick the offline policy (KnnPolicy) computes a_o from the observation of
that instant and holds it in discrete state; the PoseTargetIntegrator, updated at the same
instant, applies the action held from the previous tick. ResidualPolicy stores on the same tick
what it observes (y_T, y_A, X_WE) and the action applied at that tick (a_prev = a_o + a_r of the
previous period, computed from its own inputs, so there is no algebraic loop); its output, held
until the next tick, is the actor's residual for that observation and the a_o of the same tick
(read from the offline policy's output, which holds it). So the integrator always applies
a_o + a_r of one and the same observation.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from pydrake.common.value import Value
from pydrake.math import RigidTransform
from pydrake.systems.framework import Context, Diagram, LeafSystem

from mimictouch_drake.actions import ACTION_SIZE
from mimictouch_drake.policies.residual.actor import RESIDUAL_LIMITS, ResidualActor, ScaleResidual
from mimictouch_drake.policies.residual.observation import ObservationNormalizer

if TYPE_CHECKING:
    from mimictouch_drake.learning.encoders import Encoders

COMMAND_PORT = "residual.command"


class ResidualPolicy(LeafSystem):
    """a_r = limits * actor(observation): the residual policy of a trained actor, or (actor None)
    of a command in [-1, 1]^6 given on the `residual.command` input (the RL environment's action).

    Every `1 / rate` s (offset 0, the offline policy's tick) it stores y_T, y_A, X_WE and the
    action applied at that tick, a_prev = offline_action + a_r, in discrete state. Outputs
    `residual_action` (zero before the first tick; deterministic: the actor's mean, squashed)
    and `observation` (`ObservationNormalizer.observation` of the stored values with the current
    offline_action).

    .. pydrake_system::

        name: ResidualPolicy
        input_ports:
        - y_T
        - y_A
        - X_WE
        - offline_action
        - residual.command (only without an actor)
        output_ports:
        - residual_action
        - observation
    """

    def __init__(self, *, normalizer: ObservationNormalizer, actor: ResidualActor | None = None,
                 rate: float = 15.0):
        super().__init__()
        if not rate > 0:
            raise ValueError(f"ResidualPolicy: rate must be > 0 Hz, got {rate}")
        if actor is not None and actor.obs_size != normalizer.size:
            raise ValueError(f"ResidualPolicy: the actor takes {actor.obs_size} inputs, the "
                             f"observation has {normalizer.size}")
        self._normalizer = normalizer
        self._actor = actor.eval() if actor is not None else None
        nT, nA = normalizer.tactile_dim, normalizer.audio_dim
        self._y_T = self.DeclareVectorInputPort("y_T", nT)
        self._y_A = self.DeclareVectorInputPort("y_A", nA)
        self._X_WE = self.DeclareAbstractInputPort("X_WE", Value(RigidTransform()))
        self._a_o = self.DeclareVectorInputPort("offline_action", ACTION_SIZE)
        self._command = (self.DeclareVectorInputPort(COMMAND_PORT, ACTION_SIZE)
                         if actor is None else None)
        self._slices = {"y_T": slice(0, nT), "y_A": slice(nT, nT + nA),
                        "X_WE": slice(nT + nA, nT + nA + 16),
                        "a_prev": slice(nT + nA + 16, nT + nA + 22),
                        "started": slice(nT + nA + 22, nT + nA + 23)}
        self._state = self.DeclareDiscreteState(nT + nA + 23)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / rate, 0.0, self._tick)
        tickets = {self.discrete_state_ticket(self._state),
                   self.input_port_ticket(self._a_o.get_index())}
        if self._command is not None:
            tickets.add(self.input_port_ticket(self._command.get_index()))
        self._residual = self.DeclareVectorOutputPort(
            "residual_action", ACTION_SIZE, self._calc_residual, prerequisites_of_calc=tickets)
        self.DeclareVectorOutputPort(
            "observation", normalizer.size, self._calc_observation,
            prerequisites_of_calc={self.discrete_state_ticket(self._state),
                                   self.input_port_ticket(self._a_o.get_index())})

    @property
    def normalizer(self) -> ObservationNormalizer:
        return self._normalizer

    def _initial(self) -> np.ndarray:
        x = np.zeros(self._state_size())
        x[self._slices["X_WE"]] = np.eye(4).reshape(-1)
        return x

    def _state_size(self) -> int:
        return self._slices["started"].stop

    def _initialize(self, context, state):
        state.get_mutable_vector(self._state).set_value(self._initial())

    def _tick(self, context, state):
        x = np.array(context.get_discrete_state(self._state).value())
        applied = self._a_o.Eval(context) + np.clip(self._residual.Eval(context),
                                                    -RESIDUAL_LIMITS, RESIDUAL_LIMITS)
        x[self._slices["y_T"]] = self._y_T.Eval(context)
        x[self._slices["y_A"]] = self._y_A.Eval(context)
        x[self._slices["X_WE"]] = self._X_WE.Eval(context).GetAsMatrix4().reshape(-1)
        x[self._slices["a_prev"]] = applied
        x[self._slices["started"]] = 1.0
        state.get_mutable_vector(self._state).set_value(x)

    def Stored(self, context: Context) -> dict:
        """What the last tick stored: y_T, y_A, X_WE (4, 4), a_prev and started (bool)."""
        x = context.get_discrete_state(self._state).value()
        out = {k: np.array(x[s]) for k, s in self._slices.items()}
        out["X_WE"] = out["X_WE"].reshape(4, 4)
        out["started"] = bool(out["started"][0] > 0.5)
        return out

    def _observation(self, context) -> np.ndarray:
        stored = self.Stored(context)
        features = self._normalizer.features(stored["y_T"], stored["y_A"], stored["X_WE"])
        return self._normalizer.observation(features, self._a_o.Eval(context), stored["a_prev"])

    def _calc_observation(self, context, output):
        output.SetFromVector(self._observation(context))

    def _calc_residual(self, context, output):
        x = context.get_discrete_state(self._state).value()
        if x[self._slices["started"]][0] < 0.5:
            output.SetFromVector(np.zeros(ACTION_SIZE))
            return
        if self._actor is not None:
            u = self._actor.act(self._observation(context))
        else:
            u = self._command.Eval(context)
            if not np.all(np.isfinite(u)):
                raise ValueError(f"ResidualPolicy: {COMMAND_PORT} is not finite: {u}")
        output.SetFromVector(ScaleResidual(u))


def MakeResidualWithEncoders(residual: ResidualPolicy, encoders: Encoders) -> Diagram:
    """The residual policy with its own tactile and audio encoders, for a base policy that has
    none (the scripted insertion): inputs X_WE, tactile.image, audio.window, offline_action (and
    residual.command); outputs residual_action, observation."""
    from mimictouch_drake.policies.with_encoders import WithEncoders

    residual.set_name("residual_policy")
    return WithEncoders(residual, encoders, name="residual", export_embeddings=False)
