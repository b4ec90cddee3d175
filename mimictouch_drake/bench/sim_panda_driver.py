"""SimPandaDriver: the Franka driver's side of the LCM protocol, on the simulated station."""

from __future__ import annotations

from drake import lcmt_panda_command, lcmt_panda_status
from pydrake.common.value import Value
from pydrake.systems.framework import LeafSystem

from mimictouch_drake.hardware.lcm_bus import CLOCKS, NowMicros

NUM_JOINTS = 7


class SimPandaDriver(LeafSystem):
    """Does with lcmt_panda_command what Drake's Franka driver does in --control_mode=position,
    and reports the simulated arm as lcmt_panda_status.

    Every `period` (the driver's control loop) the latest command message is checked as the
    driver checks it (control_mode_expected CONTROL_MODE_POSITION, 7 positions, no velocities
    or torques; anything else raises, as the driver throws) and, unless it is older than
    `expire_sec` by its utime on `clock` (the driver's --expire_sec), becomes the commanded
    position; an expired command is ignored and the last one held. Before any command the
    commanded position is the measured one at initialization (the driver starts from the
    robot's position).

    `position` is the commanded position (connect it to the station's `panda.position`);
    `lcmt_panda_status` is the status of the arm `state` (7 q + 7 v) stamped on `clock`, with
    the commanded position as joint_position_desired (publish it with an LcmPublisherSystem).
    `counts` is [commands applied, commands expired].

    .. pydrake_system::

        name: SimPandaDriver
        input_ports:
        - lcmt_panda_command
        - state
        output_ports:
        - position
        - lcmt_panda_status
        - counts
    """

    def __init__(self, *, period: float, expire_sec: float, clock: str):
        super().__init__()
        if clock not in CLOCKS:
            raise ValueError(f"SimPandaDriver: clock must be one of {list(CLOCKS)}, got '{clock}'")
        self._clock = clock
        self._expire_us = expire_sec * 1e6
        self._command = self.DeclareAbstractInputPort("lcmt_panda_command",
                                                      Value(lcmt_panda_command()))
        self._state = self.DeclareVectorInputPort("state", 2 * NUM_JOINTS)
        self._position = self.DeclareDiscreteState(NUM_JOINTS)
        self._counts = self.DeclareDiscreteState(2)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareStateOutputPort("position", self._position)
        self.DeclareStateOutputPort("counts", self._counts)
        self.DeclareAbstractOutputPort("lcmt_panda_status", lambda: Value(lcmt_panda_status()),
                                       self._calc_status)

    def _initialize(self, context, state):
        state.get_mutable_vector(self._position).set_value(
            self._state.Eval(context)[:NUM_JOINTS])
        state.get_mutable_vector(self._counts).set_value([0.0, 0.0])

    def _update(self, context, state):
        message = self._command.Eval(context)
        if message.utime == 0 and message.num_joint_position == 0:
            return  # nothing received yet
        if (message.control_mode_expected != lcmt_panda_status.CONTROL_MODE_POSITION
                or message.num_joint_velocity != 0 or message.num_joint_torque != 0
                or message.num_joint_position != NUM_JOINTS):
            raise RuntimeError(
                f"SimPandaDriver: received a command with control_mode_expected "
                f"{message.control_mode_expected}, {message.num_joint_position} positions, "
                f"{message.num_joint_velocity} velocities and {message.num_joint_torque} "
                f"torques; the position driver takes mode {lcmt_panda_status.CONTROL_MODE_POSITION} "
                f"with {NUM_JOINTS} positions only")
        applied, expired = context.get_discrete_state(self._counts).value()
        if abs(NowMicros(self._clock, context) - message.utime) > self._expire_us:
            state.get_mutable_vector(self._counts).set_value([applied, expired + 1])
            return
        state.get_mutable_vector(self._position).set_value(message.joint_position)
        state.get_mutable_vector(self._counts).set_value([applied + 1, expired])

    def _calc_status(self, context, output):
        x = self._state.Eval(context)
        q_desired = context.get_discrete_state(self._position).value()
        zeros = [0.0] * NUM_JOINTS
        message = lcmt_panda_status()
        message.utime = NowMicros(self._clock, context)
        message.num_joints = NUM_JOINTS
        message.joint_position = [float(v) for v in x[:NUM_JOINTS]]
        message.joint_position_desired = [float(v) for v in q_desired]
        message.joint_velocity = [float(v) for v in x[NUM_JOINTS:]]
        message.joint_velocity_desired = list(zeros)
        message.joint_acceleration_desired = list(zeros)
        message.joint_torque = list(zeros)
        message.joint_torque_desired = list(zeros)
        message.joint_torque_external = list(zeros)
        message.control_command_success_rate = 1.0
        message.robot_mode = lcmt_panda_status.kMove
        message.robot_utime = message.utime
        message.control_mode = lcmt_panda_status.CONTROL_MODE_POSITION
        output.set_value(message)
