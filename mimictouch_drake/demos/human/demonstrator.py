"""HumanDemonstrator: a simulated person inserting a held peg by feel (MimicTouch section 3.1)."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import Value
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.framework import BasicVector, LeafSystem

from mimictouch_drake.demos.human.strategy import HumanStrategy
from mimictouch_drake.demos.human.style import HumanStyle


class HumanDemonstrator(LeafSystem):
    """A person holding the peg between index finger (the GelSight gel) and thumb, inserting it the
    way people do (`demos/human/strategy.py`): reach above the hole as seen, tilt the peg, come down
    until the touch of the rim is felt, slide towards the hole by feel keeping a light axial load
    until the lowest edge drops over the rim, go on to the hole's centre as located by that drop,
    straighten, and push to depth, searching in a small spiral while stuck. It reacts to the
    fingertip pose, the pad force and the sound (a loud impact makes it slow down); nothing is
    precomputed except where it saw the hole. The demo's `style` (`demos/human/style.py`) sets
    speed, tilt, approach direction, hesitations and its kind: nominal, suboptimal (wanders,
    slower), careless (skips the sliding and straightens where it touched) or quitter (gives up
    after a short slide). With `blank_touch` the pad force reads zero: the person cannot tell
    contact. After `give_up_time` s without success the person gives up and lifts the peg away.

    Inputs: `X_WE` (the fingertip frame E, between the pads), `pad_force` ([normal, shear_x,
    shear_y] on the gel, N), `audio_window`. Outputs: `hand_desired_state` (the PD targets of the
    hand's actuators: chain positions x, y, z, yaw, pitch, roll, two ignored finger entries, then
    zero velocities), `X_WE_desired` and `phase` (`demos/human/strategy.py`'s PHASE_NAMES).

    .. pydrake_system::

        name: HumanDemonstrator
        input_ports:
        - X_WE
        - pad_force
        - audio_window
        output_ports:
        - hand_desired_state
        - X_WE_desired
        - phase
    """

    def __init__(self, *, X_WF_seen: RigidTransform, X_WE_start: RigidTransform, X_HE: RigidTransform,
                 peg_bottom_offset: float, peg_radius: float, hole_radius: float,
                 audio_window_size: int, style: HumanStyle, rate: float = 60.0,
                 blank_touch: bool = False, touch_threshold: float = 0.35, slide_load: float = 1.5,
                 drop_threshold: float = 0.0025, insert_depth: float = 0.034,
                 push_lead: float = 0.012, give_up_time: float = 6.5):
        super().__init__()
        if not rate > 0 or not give_up_time > 0:
            raise ValueError(f"HumanDemonstrator: rate and give_up_time must be > 0, got {rate}, "
                             f"{give_up_time}")
        self._strategy = HumanStrategy(
            X_WF_seen=X_WF_seen, X_WE_start=X_WE_start, style=style,
            peg_bottom_offset=peg_bottom_offset, peg_radius=peg_radius, hole_radius=hole_radius,
            dt=1.0 / rate, blank_touch=blank_touch, touch_threshold=touch_threshold,
            slide_load=slide_load, drop_threshold=drop_threshold, insert_depth=insert_depth,
            push_lead=push_lead, give_up_time=give_up_time,
            audio_chunk=max(1, audio_window_size // 7))
        self._X_EH = X_HE.inverse()
        self._roll_ref = RollPitchYaw((X_WE_start @ self._X_EH).rotation()).vector()
        self._state = self.DeclareDiscreteState(self._strategy.initial_state())
        self._pose = self.DeclareAbstractInputPort("X_WE", Value(RigidTransform()))
        self._force = self.DeclareVectorInputPort("pad_force", 3)
        self._audio = self.DeclareVectorInputPort("audio_window", audio_window_size)
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / rate, 0.0, self._update)
        self.DeclareVectorOutputPort("hand_desired_state", 16, self._calc_desired_state)
        self.DeclareAbstractOutputPort("X_WE_desired", lambda: Value(RigidTransform()),
                                       self._calc_desired_pose)
        self.DeclareVectorOutputPort("phase", 1, lambda c, o: o.SetFromVector(
            [self._strategy.phase(c.get_discrete_state(self._state).value())]))

    def _update(self, context, discrete_state):
        x = self._strategy.step(context.get_discrete_state(self._state).value(), context.get_time(),
                                self._pose.Eval(context), self._force.Eval(context),
                                self._audio.Eval(context))
        discrete_state.get_mutable_vector(self._state).SetFromVector(x)

    def _desired_pose(self, context) -> RigidTransform:
        return self._strategy.desired_pose(context.get_discrete_state(self._state).value())

    def _calc_desired_pose(self, context, output):
        output.set_value(self._desired_pose(context))

    def _calc_desired_state(self, context, output: BasicVector):
        X_WH = self._desired_pose(context) @ self._X_EH
        rpy = RollPitchYaw(X_WH.rotation()).vector()
        rpy = self._roll_ref + (rpy - self._roll_ref + np.pi) % (2 * np.pi) - np.pi
        q = np.concatenate([X_WH.translation(), [rpy[2], rpy[1], rpy[0]], [0.0, 0.0]])
        output.SetFromVector(np.concatenate([q, np.zeros(8)]))
