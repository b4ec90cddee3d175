"""The hardware station: the same ports as the simulated one, Drake's Panda message layout, the
command guard's limits, the watchdog, and clear errors for missing devices. All LCM traffic is
in-process (memq://)."""

from __future__ import annotations

import sys
import types

import numpy as np
import pytest
from drake import lcmt_panda_command, lcmt_panda_status, lcmt_schunk_wsg_command
from pydrake.manipulation import PandaCommandSender, PandaControlMode
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, PortDataType
from pydrake.systems.lcm import LcmPublisherSystem
from pydrake.systems.sensors import ImageRgb8U

import mimictouch_drake.hardware.lcm_bus as lcm_bus
from mimictouch_drake.hardware.audio_sources import AudioQueue, SoundDeviceAudio
from mimictouch_drake.hardware.frame_sources import CameraFrames, FrameQueue
from mimictouch_drake.hardware.panda_command_guard import PandaPositionCommand, UnsafeCommandError
from mimictouch_drake.scenario import LoadScenario
from mimictouch_drake.station import MakeStation
from mimictouch_drake.world import ComputeStartState

MEMQ = "{hardware: {lcm_url: 'memq://', panda: {clock: simulation}}}"


def _scenario(extra: str = ""):
    text = ("hardware: {lcm_url: 'memq://', panda: {clock: simulation, status_wait_timeout: 0"
            + (", " + extra if extra else "") + "}}")
    return LoadScenario(scenario_text=text)


def _ports(system):
    ports = {}
    for i in range(system.num_input_ports()):
        p = system.get_input_port(i)
        ports[("in", p.get_name())] = p
    for i in range(system.num_output_ports()):
        p = system.get_output_port(i)
        ports[("out", p.get_name())] = p
    return ports


def _hardware_station(scenario, *, sensors: bool = True):
    frames, audio = FrameQueue(), AudioQueue(scenario.microphone.sample_rate)
    frames.put(np.full((300, 400, 3), 128, np.uint8))
    lcm = lcm_bus.MakeLcm("memq://")
    return MakeStation(scenario, hardware=True, lcm=lcm, frame_source=frames, audio_source=audio,
                       sensors=sensors)


def test_simulated_and_hardware_stations_export_the_same_ports():
    scenario = _scenario()
    sim = MakeStation(scenario)
    hw = _hardware_station(scenario)
    sim_ports, hw_ports = _ports(sim), _ports(hw)
    assert set(sim_ports) == set(hw_ports)
    assert {("in", "panda.position"), ("out", "tactile.image"), ("out", "audio.window")} <= set(hw_ports)
    sim_context, hw_context = sim.CreateDefaultContext(), hw.CreateDefaultContext()
    for key, port in sim_ports.items():
        other = hw_ports[key]
        assert port.get_data_type() == other.get_data_type(), key
        if port.get_data_type() == PortDataType.kVectorValued:
            assert port.size() == other.size(), key
        elif key[0] == "out":
            a, b = port.Eval(sim_context), other.Eval(hw_context)
            assert type(a) is type(b), key
            if isinstance(a, ImageRgb8U):
                assert (a.width(), a.height()) == (b.width(), b.height()) == (320, 240)
    assert sim_ports[("out", "audio.window")].size() == 22050
    assert sim_ports[("out", "audio.chunk")].size() == 2940
    assert isinstance(hw_ports[("out", "ee.X_WE")].Eval(hw_context), RigidTransform)


def test_scenario_can_choose_the_hardware_station():
    scenario = LoadScenario(scenario_text="hardware: {enabled: true, lcm_url: 'memq://'}")
    station = MakeStation(scenario, sensors=False, lcm=lcm_bus.MakeLcm("memq://"))
    assert station.HasSubsystemNamed("panda_command_guard")
    assert not station.HasSubsystemNamed("plant")


def test_position_command_is_laid_out_as_drakes_panda_command_sender():
    """Our message, byte for byte the one Drake's PandaCommandSender makes (same utime)."""
    lcm = lcm_bus.MakeLcm("memq://")
    received = []
    lcm.Subscribe("CHECK", received.append)
    builder = DiagramBuilder()
    sender = builder.AddSystem(PandaCommandSender(7, PandaControlMode.kPosition))
    publisher = builder.AddSystem(LcmPublisherSystem.Make(
        channel="CHECK", lcm_type=lcmt_panda_command, lcm=lcm, use_cpp_serializer=True))
    builder.Connect(sender.get_output_port(), publisher.get_input_port())
    builder.ExportInput(sender.get_position_input_port(), "position")
    diagram = builder.Build()
    q = np.array([0.1, -0.2, 0.3, -1.9, 0.05, 2.1, 0.7])
    context = diagram.CreateDefaultContext()
    context.SetTime(1.25)
    diagram.get_input_port().FixValue(context, q)
    publisher.ForcedPublish(publisher.GetMyContextFromRoot(context))
    lcm.HandleSubscriptions(0)
    assert len(received) == 1
    assert PandaPositionCommand(q, 1_250_000).encode() == received[0]


class Rig:
    """The hardware station alone on memq, with a test playing the driver: it publishes status
    by hand and records the commands that come out."""

    def __init__(self, scenario, *, q_command=None):
        self.scenario = scenario
        self.station = _hardware_station(scenario, sensors=False)
        self.lcm = self.station.get_lcm()
        self.commands = []
        self.hand_commands = []
        self.lcm.Subscribe("PANDA_COMMAND",
                           lambda data: self.commands.append(lcmt_panda_command.decode(data)))
        self.lcm.Subscribe("PANDA_HAND_COMMAND", lambda data: self.hand_commands.append(
            lcmt_schunk_wsg_command.decode(data)))
        self.simulator = Simulator(self.station)
        self.context = self.simulator.get_mutable_context()
        self.q0 = ComputeStartState(scenario.start, scenario.robot).q_arm
        self.command(self.q0 if q_command is None else q_command)
        self.grip([0.0, 40.0])

    def command(self, q):
        self.station.GetInputPort("panda.position").FixValue(self.context, np.asarray(q, float))

    def grip(self, command):
        self.station.GetInputPort("gripper.command").FixValue(self.context, command)

    def status(self, q, t):
        message = lcmt_panda_status()
        message.utime = int(round(t * 1e6))
        message.num_joints = 7
        message.joint_position = list(q)
        message.joint_velocity = [0.0] * 7
        for name in ("joint_position_desired", "joint_velocity_desired",
                     "joint_acceleration_desired", "joint_torque", "joint_torque_desired",
                     "joint_torque_external"):
            setattr(message, name, [0.0] * 7)
        self.lcm.Publish("PANDA_STATUS", message.encode())

    def guard_output(self, name):
        guard = self.station.GetSubsystemByName("panda_command_guard")
        return guard.GetOutputPort(name).Eval(guard.GetMyContextFromRoot(self.context))


def test_watchdog_holds_the_measured_position_when_status_stops():
    period = 0.005  # status and command period
    timeout = 1.5 * period
    rig = Rig(_scenario(f"status_timeout: {timeout}"))
    q_measured = rig.q0 + 0.002  # what the "robot" reports: distinguishable from any command
    rig.status(q_measured, 0.0)
    rig.simulator.Initialize()
    t_stop = 0.1
    ramp = {}
    for k in range(1, 41):
        t = k * period
        q = rig.q0.copy()
        q[0] += 0.0005 * k  # a slow ramp (0.1 rad/s) for the controller's command
        ramp[k] = q[0]
        rig.command(q)
        rig.simulator.AdvanceTo(t)
        if t <= t_stop + 1e-9:
            rig.status(q_measured, t)
    t_last = t_stop
    sent = [(m.utime * 1e-6, np.array(m.joint_position)) for m in rig.commands]
    assert len(sent) > 30
    followed = [(t, q) for t, q in sent if t <= t_last + timeout]
    held = [(t, q) for t, q in sent if t >= t_last + timeout + 2 * period - 1e-9]
    # Before the timeout every command is the controller's (the input while it was decided,
    # one period before it was sent); after it, the last measured position.
    for t, q in followed:
        assert q[0] == ramp[round(t / period)] and q[1] == rig.q0[1], (t, q)
    assert held, "no command after the timeout"
    for t, q in held:
        np.testing.assert_array_equal(q, q_measured)
    # The hold is decided at the first check (one per status period) after the timeout, sent
    # one command period later, and latched.
    assert rig.guard_output("watchdog_tripped")[0] == 1.0
    np.testing.assert_array_equal(rig.guard_output("commanded_position"), q_measured)
    first_hold = min(t for t, q in sent if np.array_equal(q, q_measured))
    decided = first_hold - period
    assert t_last + timeout < decided <= t_last + timeout + period + 1e-9
    # Every command carries the time it was sent: the driver's expiry check needs it.
    utimes = [m.utime for m in rig.commands]
    assert utimes == sorted(utimes) and len(set(utimes)) == len(utimes)


def test_no_command_is_sent_before_the_first_status():
    rig = Rig(_scenario())
    rig.simulator.Initialize()
    rig.simulator.AdvanceTo(0.05)
    assert rig.commands == []


def test_missing_driver_fails_at_start_saying_what_to_run():
    scenario = LoadScenario(scenario_text="hardware: {lcm_url: 'memq://', panda: "
                                          "{status_wait_timeout: 0.05}}")
    station = MakeStation(scenario, hardware=True, sensors=False, lcm=lcm_bus.MakeLcm("memq://"))
    with pytest.raises(RuntimeError, match=r"PANDA_STATUS at url memq://: no driver answered "
                                           r"within 0\.05 s.*Franka driver.*mimictouch sim-driver"):
        station.Initialize(Simulator(station))


def _q_with(q0, joint, value):
    q = np.array(q0, dtype=float)
    q[joint] = value
    return q


@pytest.mark.parametrize("case, pattern", [
    ("above_limit", r"panda_joint4 commanded to -0\.0500 rad, outside its limits"),
    ("nan", r"malformed joint command"),
    ("jump", r"panda_joint1 would move at .* rad/s .* above its limit 2\.175"),
    ("workspace", r"end-effector would be at .* z outside the workspace \[0\.3, 0\.52\]"),
])
def test_out_of_limit_or_malformed_command_is_rejected_and_nothing_is_sent(case, pattern):
    extra = "workspace_lower: [0.23, -0.37, 0.3]" if case == "workspace" else ""
    rig = Rig(_scenario(extra))
    bad = {"above_limit": _q_with(rig.q0, 3, -0.05),
           "nan": _q_with(rig.q0, 2, np.nan),
           "jump": _q_with(rig.q0, 0, rig.q0[0] + 0.05),  # 10 rad/s over one 5 ms period
           "workspace": rig.q0}[case]  # E starts at z = 0.22 m, below the raised floor
    rig.command(bad)
    rig.status(rig.q0, 0.0)
    rig.simulator.Initialize()
    with pytest.raises(UnsafeCommandError, match=pattern) as info:
        rig.simulator.AdvanceTo(0.05)
    assert "nothing was sent" in str(info.value)
    rig.lcm.HandleSubscriptions(0)
    assert rig.commands == []


def test_gripper_force_above_the_limit_is_rejected_and_nothing_is_sent():
    rig = Rig(_scenario())
    rig.grip([0.0, 100.0])
    rig.status(rig.q0, 0.0)
    with pytest.raises(UnsafeCommandError, match=r"grasp force 100\.0 N is outside \[0, 70\.0\]"):
        rig.simulator.Initialize()
        rig.simulator.AdvanceTo(0.2)
    rig.lcm.HandleSubscriptions(0)
    assert rig.hand_commands == []


def test_gripper_command_is_the_franka_hand_drivers_message():
    rig = Rig(_scenario())
    rig.grip([0.035, 30.0])
    rig.status(rig.q0, 0.0)
    rig.simulator.Initialize()
    rig.simulator.AdvanceTo(0.15)
    rig.lcm.HandleSubscriptions(0)
    assert rig.hand_commands
    assert rig.hand_commands[-1].target_position_mm == pytest.approx(35.0)
    assert rig.hand_commands[-1].force == pytest.approx(30.0)


# --- Missing devices ------------------------------------------------------------------------


def test_missing_camera_device_says_which_and_how_to_fix():
    with pytest.raises(RuntimeError, match=r"no camera device '/dev/video97'.*hardware\.gelsight\.device"):
        CameraFrames("/dev/video97")
    with pytest.raises(RuntimeError, match=r"could not open camera '97'.*ls /dev/video"):
        CameraFrames("97")
    scenario = LoadScenario(scenario_text="hardware: {lcm_url: 'memq://', gelsight: "
                                          "{device: /dev/video97}}")
    with pytest.raises(RuntimeError, match="/dev/video97"):
        MakeStation(scenario, hardware=True, lcm=lcm_bus.MakeLcm("memq://"),
                    audio_source=AudioQueue(44100.0))


def test_missing_sounddevice_says_pip_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "sounddevice", None)  # import fails as if not installed
    with pytest.raises(RuntimeError, match=r"'sounddevice' package is not installed.*"
                                           r"pip install sounddevice"):
        SoundDeviceAudio("USB Audio")


def test_missing_audio_device_says_which_and_lists_inputs(monkeypatch):
    fake = types.ModuleType("sounddevice")

    def query_devices(device=None, kind=None):
        if device is None and kind is None:
            return [{"name": "Built-in Microphone", "max_input_channels": 2}]
        raise ValueError(f"No input device matching {device!r}")

    fake.query_devices = query_devices
    monkeypatch.setitem(sys.modules, "sounddevice", fake)
    with pytest.raises(RuntimeError, match=r"no audio input device 'Contact Mic 9'.*"
                                           r"0: Built-in Microphone.*hardware\.microphone\.device"):
        SoundDeviceAudio("Contact Mic 9")


def test_audio_device_that_does_not_exist_fails_clearly_with_what_is_installed():
    """The real library path: not installed here gives the pip hint; installed, the device."""
    with pytest.raises(RuntimeError) as info:
        SoundDeviceAudio("no-such-contact-microphone-xyz")
    message = str(info.value)
    assert ("pip install sounddevice" in message or "libportaudio2" in message
            or "no-such-contact-microphone-xyz" in message), message
