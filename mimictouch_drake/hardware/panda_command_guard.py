"""PandaCommandGuard: checks joint position commands, watches the status stream, publishes commands.

The last step before the robot: every command is checked against the joint position limits, the
joint speed limits (between consecutive commands) and the workspace box of the end-effector, and
stamped with the time it is sent, which Drake's Franka driver compares with its own clock (it
drops commands older than its --expire_sec and holds the last one). A watchdog stops following
the controller when status messages stop arriving and holds the last measured position.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from drake import lcmt_panda_command, lcmt_panda_status
from pydrake.common.value import Value
from pydrake.lcm import DrakeLcmInterface
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import LeafSystem

from mimictouch_drake.hardware.lcm_bus import CLOCKS, NowMicros
from mimictouch_drake.panda import ARM_JOINTS, EE_FRAME

NUM_JOINTS = 7


class UnsafeCommandError(RuntimeError):
    """A joint command is malformed or outside the hardware limits; it was not sent."""


def PandaPositionCommand(q: Sequence[float], utime: int) -> lcmt_panda_command:
    """The lcmt_panda_command of a position command, laid out as Drake's PandaCommandSender
    lays it out (position only, control_mode_expected = CONTROL_MODE_POSITION)."""
    message = lcmt_panda_command()
    message.utime = int(utime)
    message.num_joint_position = len(q)
    message.joint_position = [float(x) for x in q]
    message.num_joint_velocity = 0
    message.joint_velocity = []
    message.num_joint_torque = 0
    message.joint_torque = []
    message.control_mode_expected = lcmt_panda_status.CONTROL_MODE_POSITION
    return message


class PandaCommandGuard(LeafSystem):
    """Checks, stamps and publishes the Panda's joint position commands; holds on lost status.

    Every `period` a discrete update takes the `position` input (7 joint positions, rad) and the
    latest `lcmt_panda_status` (the Python message from an LcmSubscriberSystem), and decides the
    command to send:

    - before the first status message nothing is sent (no robot is known to be there);
    - when the newest status is older than `status_timeout` (by its utime, on `clock`), the
      watchdog trips: from then on the command is the joint position of the last status (the
      last measured position), until the context is re-initialized;
    - otherwise the input is checked and becomes the command. It must be 7 finite numbers,
      within [position_lower, position_upper], move no joint faster than `velocity_limit` from
      the previous command (from the measured position for the first), and put the end-effector
      frame E (forward kinematics on `control_plant`) inside [workspace_lower, workspace_upper].
      A command that fails raises UnsafeCommandError naming the joint or the axis, the value
      and the limit; it is not stored and nothing is sent.

    A periodic publish event at the same period sends the stored command as an
    lcmt_panda_command on `channel`, stamped with the time of sending (`utime`, microseconds, on
    `clock`): the command decided at t_k is sent at t_(k+1).

    Outputs: `commanded_position` (the last command decided, 7) and `watchdog_tripped` (1.0 once
    the watchdog has tripped, else 0.0).

    .. pydrake_system::

        name: PandaCommandGuard
        input_ports:
        - position
        - lcmt_panda_status
        output_ports:
        - commanded_position
        - watchdog_tripped
    """

    def __init__(self, *, lcm: DrakeLcmInterface, channel: str, period: float, clock: str,
                 control_plant: MultibodyPlant, position_lower: Sequence[float],
                 position_upper: Sequence[float], velocity_limit: Sequence[float],
                 workspace_lower: Sequence[float], workspace_upper: Sequence[float],
                 status_timeout: float):
        super().__init__()
        if not period > 0:
            raise ValueError(f"PandaCommandGuard: period must be > 0 s, got {period}")
        if not status_timeout > 0:
            raise ValueError(f"PandaCommandGuard: status_timeout must be > 0 s, got {status_timeout}")
        if clock not in CLOCKS:
            raise ValueError(f"PandaCommandGuard: clock must be one of {list(CLOCKS)}, got '{clock}'")
        self._lcm = lcm
        self._channel = channel
        self._period = float(period)
        self._clock = clock
        self._timeout_us = status_timeout * 1e6
        self._lower = np.asarray(position_lower, dtype=float)
        self._upper = np.asarray(position_upper, dtype=float)
        self._v_max = np.asarray(velocity_limit, dtype=float)
        self._box = (np.asarray(workspace_lower, dtype=float),
                     np.asarray(workspace_upper, dtype=float))
        self._plant = control_plant
        self._plant_context = control_plant.CreateDefaultContext()
        self._frame_E = control_plant.GetFrameByName(EE_FRAME)

        self._position = self.DeclareVectorInputPort("position", NUM_JOINTS)
        self._status = self.DeclareAbstractInputPort("lcmt_panda_status",
                                                     Value(lcmt_panda_status()))
        # [valid (a command has been decided), tripped, q (7)]
        self._state = self.DeclareDiscreteState(2 + NUM_JOINTS)
        self.DeclareInitializationDiscreteUpdateEvent(self._reset)
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._update)
        self.DeclarePeriodicPublishEvent(self._period, 0.0, self._publish)
        self.DeclareVectorOutputPort(
            "commanded_position", NUM_JOINTS,
            lambda context, out: out.SetFromVector(self._stored(context)[2:]),
            prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort(
            "watchdog_tripped", 1,
            lambda context, out: out.SetFromVector(self._stored(context)[1:2]),
            prerequisites_of_calc={self.xd_ticket()})

    def _stored(self, context) -> np.ndarray:
        return context.get_discrete_state(self._state).value()

    def _reset(self, context, state):
        state.get_mutable_vector(self._state).set_value(np.zeros(2 + NUM_JOINTS))

    def _update(self, context, state):
        valid, tripped, *q_last = self._stored(context)
        status = self._status.Eval(context)
        if status.num_joints == 0:
            return  # no status yet: nothing to command
        measured = np.asarray(status.joint_position, dtype=float)
        age_us = NowMicros(self._clock, context) - status.utime
        if tripped or age_us > self._timeout_us:
            q = np.asarray(q_last) if tripped else measured
            state.get_mutable_vector(self._state).set_value(np.concatenate([[1.0, 1.0], q]))
            return
        q = np.asarray(self._position.Eval(context), dtype=float)
        self.Check(q, np.asarray(q_last) if valid else measured)
        state.get_mutable_vector(self._state).set_value(np.concatenate([[1.0, 0.0], q]))

    def Check(self, q: np.ndarray, q_previous: np.ndarray) -> None:
        """Raises UnsafeCommandError unless `q` may follow `q_previous` one period later."""
        q = np.asarray(q, dtype=float)
        if q.shape != (NUM_JOINTS,) or not np.all(np.isfinite(q)):
            raise UnsafeCommandError(
                f"PandaCommandGuard: malformed joint command {q.tolist()}: expected "
                f"{NUM_JOINTS} finite joint positions (rad); nothing was sent")
        for i in range(NUM_JOINTS):
            if not self._lower[i] <= q[i] <= self._upper[i]:
                raise UnsafeCommandError(
                    f"PandaCommandGuard: {ARM_JOINTS[i]} commanded to {q[i]:.4f} rad, outside "
                    f"its limits [{self._lower[i]:.4f}, {self._upper[i]:.4f}] rad "
                    "(hardware.panda.position_lower/position_upper); nothing was sent")
        speed = np.abs(q - q_previous) / self._period
        for i in range(NUM_JOINTS):
            if speed[i] > self._v_max[i]:
                raise UnsafeCommandError(
                    f"PandaCommandGuard: {ARM_JOINTS[i]} would move at {speed[i]:.3f} rad/s "
                    f"(from {q_previous[i]:.4f} to {q[i]:.4f} rad in {self._period} s), above its "
                    f"limit {self._v_max[i]:.3f} rad/s (hardware.panda.velocity_limit); "
                    "nothing was sent")
        self._plant.SetPositions(self._plant_context, q)
        p_WE = self._frame_E.CalcPoseInWorld(self._plant_context).translation()
        lower, upper = self._box
        for axis, name in enumerate("xyz"):
            if not lower[axis] <= p_WE[axis] <= upper[axis]:
                raise UnsafeCommandError(
                    f"PandaCommandGuard: the end-effector would be at {np.round(p_WE, 4).tolist()} "
                    f"m, {name} outside the workspace [{lower[axis]}, {upper[axis]}] m "
                    "(hardware.panda.workspace_lower/workspace_upper); nothing was sent")

    def _publish(self, context):
        valid, _, *q = self._stored(context)
        if valid:
            message = PandaPositionCommand(q, NowMicros(self._clock, context))
            self._lcm.Publish(self._channel, message.encode())
