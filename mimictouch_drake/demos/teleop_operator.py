"""TeleopOperator: a person moving the robot's end-effector to the hole, with a SpaceMouse (sight
only) or by hand (kinesthetic teaching: sight, and the contact force felt through the arm)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from pydrake.common.value import Value
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import Context, LeafSystem

from mimictouch_drake.actions import ACTION_SIZE, ClampDeltaPose, DeltaPoseBetween
from mimictouch_drake.demos.human.sight import Sight

APPROACH, DESCEND, HOLD = 0, 1, 2


@dataclass(frozen=True)
class FeltJam:
    """Touch through the arm: while descending, a contact force above `jam_force` (N) before the
    peg is in tells the operator the peg sits on the rim; they lift `lift` m and move their guess
    of the hole `search_step` m the way the rim pushes the peg sideways (the edge of the hole
    pushes towards its centre), then descend again. On the compliant arm a jam presses only a few
    newtons (about 400 N/m times the pose target's lead, at most 8 mm), so the force felt is
    small, and the lift must take back most of the lead to raise the peg at all."""

    jam_force: float = 2.0
    lift: float = 0.006
    search_step: float = 0.002


@dataclass(frozen=True)
class OperatorPreset:
    """How an operator sees and moves: sight error (m per axis) re-drawn every `look_period` s,
    speeds (m/s, rad/s), the approach height of the peg's bottom over the rim and the depth it
    aims for below it (m), and touch (None: none)."""

    sight_noise: float
    look_period: float
    approach_speed: float
    descend_speed: float
    rotation_speed: float
    approach_clearance: float = 0.01
    insert_depth: float = 0.036
    touch: FeltJam | None = None

    def validate(self) -> None:
        for name in ("look_period", "approach_speed", "descend_speed", "rotation_speed"):
            if not getattr(self, name) > 0:
                raise ValueError(f"OperatorPreset.{name}: must be > 0, got {getattr(self, name)}")
        if self.touch is not None and not self.touch.jam_force > 0:
            raise ValueError(f"FeltJam.jam_force: must be > 0, got {self.touch.jam_force}")


# A 6D mouse: slow, careful velocity commands, the hole judged from a distance; no touch.
SPACEMOUSE = OperatorPreset(sight_noise=0.005, look_period=0.5, approach_speed=0.02,
                            descend_speed=0.006, rotation_speed=np.radians(10.0))
# Hand guiding: closer (sharper sight), faster, and the contact force felt through the arm.
HAND_GUIDED = OperatorPreset(sight_noise=0.0035, look_period=0.3, approach_speed=0.03,
                             descend_speed=0.012, rotation_speed=np.radians(20.0), touch=FeltJam())


class TeleopOperator(LeafSystem):
    """Moves the end-effector towards where the operator sees the hole, as `preset` says.

    The operator looks at the peg and the hole every `look_period` s and sees the hole with
    Gaussian error `sight_noise` (drawn from `np.random.default_rng([seed, look])`, so the same
    seed gives the same episode). They move towards the seen target (above the hole, the peg's
    bottom `approach_clearance` over the rim), then down while still steering towards the seen
    axis, until the peg's bottom should be `insert_depth` below the rim. Each action is the
    commanded velocity times the policy period, from the measured pose. Without touch a peg
    caught on the rim is pushed on regardless; with touch (`FeltJam`) the operator feels the
    jam and searches. `preset` fields may be overridden by keyword (e.g. `sight_noise=0.0`).

    .. pydrake_system::

        name: TeleopOperator
        input_ports:
        - X_WE
        - contact_force (only with touch)
        output_ports:
        - action
        - phase
    """

    def __init__(self, *, preset: OperatorPreset, rate: float, hole_translation: np.ndarray,
                 peg_bottom_offset: float, seed: int, **overrides: float | FeltJam | None):
        super().__init__()
        preset = replace(preset, **overrides)
        preset.validate()
        if not rate > 0:
            raise ValueError(f"TeleopOperator: rate must be > 0, got {rate}")
        self._preset = preset
        self._period = 1.0 / rate
        self._rim_height = float(hole_translation[2])
        self._offset = peg_bottom_offset
        self._speeds = {APPROACH: preset.approach_speed, DESCEND: preset.descend_speed}
        self._rotation_step = preset.rotation_speed * self._period
        self._sight = Sight(hole_translation, noise=preset.sight_noise,
                            look_period=preset.look_period, seed=seed)
        self._R_target = RotationMatrix.MakeXRotation(np.pi)
        self._measured = self.DeclareAbstractInputPort("X_WE", Value(RigidTransform()))
        self._force = (self.DeclareVectorInputPort("contact_force", 3)
                       if preset.touch is not None else None)
        self._phase = self.DeclareDiscreteState(1)
        self._jams = self.DeclareDiscreteState(1)  # jams felt so far
        self._correction = self.DeclareDiscreteState(2)  # felt correction of the seen hole, m
        self._action = self.DeclareDiscreteState(ACTION_SIZE)
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._step)
        self.DeclareStateOutputPort("action", self._action)
        self.DeclareStateOutputPort("phase", self._phase)

    def jams(self, context: Context) -> int:
        """How many times the operator has felt the peg jam on the rim."""
        return int(context.get_discrete_state(self._jams).value()[0])

    def _felt_jam(self, context, phase: int, X_WE: RigidTransform):
        """The contact force if it tells of a jam on the rim, else None."""
        if self._force is None or phase != DESCEND:
            return None
        force = self._force.Eval(context)
        rim = self._rim_height + self._offset  # E's height when the peg's bottom is at the rim
        jammed = (np.linalg.norm(force) > self._preset.touch.jam_force
                  and X_WE.translation()[2] > rim - 0.01)
        return force if jammed else None

    def _step(self, context, state):
        phase = int(context.get_discrete_state(self._phase).value()[0])
        jams = self.jams(context)
        correction = context.get_discrete_state(self._correction).value().copy()
        action = np.zeros(ACTION_SIZE)
        if phase != HOLD:
            X_WE = self._measured.Eval(context)
            force = self._felt_jam(context, phase, X_WE)
            if force is not None:
                jams += 1
                sideways = np.linalg.norm(force[:2])
                if sideways > 0.05 * np.linalg.norm(force):
                    correction += self._preset.touch.search_step * force[:2] / sideways
                action[2] = self._preset.touch.lift
            else:
                p = self._preset
                hole = self._sight.At(context.get_time()) + [*correction, 0.0]
                height = p.approach_clearance if phase == APPROACH else -p.insert_depth
                target = RigidTransform(self._R_target, hole + [0.0, 0.0, self._offset + height])
                full = DeltaPoseBetween(X_WE, target)
                action = ClampDeltaPose(full, self._speeds[phase] * self._period,
                                        self._rotation_step)
                close = (np.linalg.norm(full[:3]) < 0.002 if phase == APPROACH
                         else full[2] > -0.001)
                if close:
                    phase += 1
        state.get_mutable_vector(self._phase).set_value([phase])
        state.get_mutable_vector(self._jams).set_value([jams])
        state.get_mutable_vector(self._correction).set_value(correction)
        state.get_mutable_vector(self._action).set_value(action)
