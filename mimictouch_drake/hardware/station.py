"""HardwareStation: the real Panda, hand, GelSight Mini and contact microphone as one Diagram.

The same exported ports, types and sizes as the simulated station (`mimictouch_drake.station`),
so the controller diagram is connected unchanged:

  panda.position (in, 7)     -> PandaCommandGuard -> lcmt_panda_command on PANDA_COMMAND
  gripper.command (in, 2)    -> PandaHandCommandSender -> lcmt_schunk_wsg_command on PANDA_HAND_COMMAND
  PANDA_STATUS (lcmt_panda_status) -> Drake's PandaStatusReceiver -> panda.state_estimated (7 q + 7 v)
                                                                  -> ForwardKinematicsPose -> ee.X_WE
  PANDA_HAND_STATUS (lcmt_schunk_wsg_status) -> Drake's SchunkWsgStatusReceiver -> gripper.state_estimated
  camera / video / image folder -> GelSightCamera -> tactile.image (ImageRgb8U, 15 Hz)
  input device / WAV            -> MicrophoneSource -> audio.window, audio.chunk

An LcmInterfaceSystem in the diagram pumps the LCM subscriptions while it simulates. The status
subscribers wait up to `hardware.panda.status_wait_timeout` at initialization for the driver's
first status, so the controller starts from the measured configuration; initialize with
`station.Initialize(simulator)` to get an error that says what to start when no driver answers.

`mimictouch_drake.station.MakeStation(scenario, hardware=True)` builds it from a scenario.
"""

from __future__ import annotations

import numpy as np
from drake import lcmt_panda_status, lcmt_schunk_wsg_command, lcmt_schunk_wsg_status
from pydrake.lcm import DrakeLcmInterface
from pydrake.manipulation import PandaStatusReceiver, SchunkWsgStatusReceiver
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.lcm import LcmInterfaceSystem, LcmPublisherSystem, LcmSubscriberSystem
from pydrake.systems.primitives import MatrixGain, Multiplexer

from mimictouch_drake.hardware.audio_sources import AudioSource, OpenAudioSource
from mimictouch_drake.hardware.config import HardwareConfig
from mimictouch_drake.hardware.frame_sources import FrameSource, OpenFrameSource
from mimictouch_drake.hardware.gelsight_camera import GelSightCamera
from mimictouch_drake.hardware.lcm_bus import MakeLcm
from mimictouch_drake.hardware.microphone_source import MicrophoneSource
from mimictouch_drake.hardware.panda_command_guard import PandaCommandGuard
from mimictouch_drake.hardware.panda_hand_command import PandaHandCommandSender
from mimictouch_drake.panda import EE_FRAME, MakeArmControlPlant, RobotConfig
from mimictouch_drake.sensors.microphone.config import ContactMicrophoneConfig
from mimictouch_drake.sensors.tactile.sensor import TactileSensorConfig
from mimictouch_drake.systems.forward_kinematics_pose import ForwardKinematicsPose

# The hand's [width, width rate] as the two finger joints' [q1, q2, v1, v2] (each half).
WIDTH_TO_FINGERS = 0.5 * np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 1.0]])


class HardwareStation(Diagram):
    """The hardware station (see the module docstring for its ports and what is inside).

    Args:
      hardware: the scenario's `hardware` section (LCM URL, channels, clock, limits, devices).
      robot: the robot section (the arm model for forward kinematics, the command period).
      tactile: the tactile section (image size and rate the camera's frames are brought to).
      microphone: the microphone section (sample rate, window, update rate).
      sensors: False leaves out the camera and the microphone (and their ports).
      lcm: the LCM to use (default: one on `hardware.lcm_url`).
      frame_source, audio_source: replace the devices `hardware.gelsight` and
        `hardware.microphone` name (any object with the sources' `read` interface: the bench's
        queues, replays).
      sensor_offset: shifts the camera's and microphone's periodic reads, s (the bench uses one
        plant step).
    """

    def __init__(self, *, hardware: HardwareConfig, robot: RobotConfig,
                 tactile: TactileSensorConfig, microphone: ContactMicrophoneConfig,
                 sensors: bool = True, lcm: DrakeLcmInterface | None = None,
                 frame_source: FrameSource | None = None, audio_source: AudioSource | None = None,
                 sensor_offset: float = 0.0):
        super().__init__()
        hardware.validate()
        self._hardware = hardware
        builder = DiagramBuilder()
        self._lcm, self._sources, self._control_plant = _AddHardwareSystems(
            builder, hardware, robot, tactile, microphone, sensors, lcm, frame_source,
            audio_source, sensor_offset)
        builder.BuildInto(self)
        self.set_name("station")

    def get_lcm(self) -> DrakeLcmInterface:
        """The LCM the station publishes and subscribes on."""
        return self._lcm

    def get_sources(self) -> list:
        """The frame and audio sources the sensors read ([] without sensors)."""
        return self._sources

    def get_control_plant(self) -> MultibodyPlant:
        """The arm-only plant the station's forward kinematics and command guard use."""
        return self._control_plant

    def Initialize(self, simulator: Simulator) -> None:
        """`simulator.Initialize()`, with a missing driver reported as what to start."""
        try:
            simulator.Initialize()
        except RuntimeError as e:
            if "Timed out without receiving any message" not in str(e):
                raise
            hw, panda = self._hardware, self._hardware.panda
            raise RuntimeError(
                f"{e}: no driver answered within {panda.status_wait_timeout} s "
                "(hardware.panda.status_wait_timeout). Start Drake's Franka driver "
                f"(franka_driver_v4 --control_mode=position --lcm_url={hw.lcm_url}) and hand "
                f"driver, or the bench (mimictouch sim-driver --lcm_url {hw.lcm_url}); check "
                f"that both ends use the same LCM URL and channels ({panda.status_channel}, "
                f"{panda.command_channel}) and that multicast reaches this machine") from None


def _AddHardwareSystems(builder, hw, robot, tactile, microphone, sensors, lcm, frame_source,
                        audio_source, sensor_offset):
    """Adds the station's systems and exports its ports; returns (lcm, sources, control plant)."""
    panda = hw.panda
    lcm = lcm if lcm is not None else MakeLcm(hw.lcm_url)
    builder.AddNamedSystem("lcm_interface", LcmInterfaceSystem(lcm))
    control_plant = MakeArmControlPlant(model=robot.model)
    wait = panda.status_wait_timeout

    # The arm: status in through Drake's receiver, commands out through the guard.
    status_cpp = builder.AddNamedSystem("panda_status_subscriber", LcmSubscriberSystem.Make(
        channel=panda.status_channel, lcm_type=lcmt_panda_status, lcm=lcm,
        use_cpp_serializer=True, wait_for_message_on_initialization_timeout=wait))
    status = builder.AddNamedSystem("panda_status_receiver", PandaStatusReceiver(7))
    builder.Connect(status_cpp.get_output_port(), status.get_input_port())
    # The watchdog reads the status's utime, which the C++ message does not show Python.
    status_py = builder.AddNamedSystem("panda_status_watch", LcmSubscriberSystem.Make(
        channel=panda.status_channel, lcm_type=lcmt_panda_status, lcm=lcm,
        wait_for_message_on_initialization_timeout=wait))
    guard = builder.AddNamedSystem("panda_command_guard", PandaCommandGuard(
        lcm=lcm, channel=panda.command_channel, period=robot.command_period,
        clock=panda.clock, control_plant=control_plant, position_lower=panda.position_lower,
        position_upper=panda.position_upper, velocity_limit=panda.velocity_limit,
        workspace_lower=panda.workspace_lower, workspace_upper=panda.workspace_upper,
        status_timeout=panda.status_timeout))
    builder.Connect(status_py.get_output_port(), guard.GetInputPort("lcmt_panda_status"))
    state = builder.AddNamedSystem("panda_state", Multiplexer([7, 7]))
    builder.Connect(status.get_position_measured_output_port(), state.get_input_port(0))
    builder.Connect(status.get_velocity_measured_output_port(), state.get_input_port(1))
    ee_pose = builder.AddNamedSystem("ee_pose", ForwardKinematicsPose(
        control_plant=control_plant, frame=control_plant.GetFrameByName(EE_FRAME)))
    builder.Connect(status.get_position_measured_output_port(), ee_pose.get_input_port())

    # The hand.
    hand = builder.AddNamedSystem("panda_hand_command_sender", PandaHandCommandSender(
        max_width=panda.hand_max_width, max_force=panda.hand_max_force, clock=panda.clock))
    hand_publisher = builder.AddNamedSystem("panda_hand_command_publisher", LcmPublisherSystem.Make(
        channel=panda.hand_command_channel, lcm_type=lcmt_schunk_wsg_command, lcm=lcm,
        publish_period=panda.hand_command_period))
    builder.Connect(hand.get_output_port(), hand_publisher.get_input_port())
    hand_status_cpp = builder.AddNamedSystem("panda_hand_status_subscriber", LcmSubscriberSystem.Make(
        channel=panda.hand_status_channel, lcm_type=lcmt_schunk_wsg_status, lcm=lcm,
        use_cpp_serializer=True))
    hand_status = builder.AddNamedSystem("panda_hand_status_receiver", SchunkWsgStatusReceiver())
    builder.Connect(hand_status_cpp.get_output_port(), hand_status.get_input_port(0))
    fingers = builder.AddNamedSystem("gripper_state", MatrixGain(WIDTH_TO_FINGERS))
    builder.Connect(hand_status.GetOutputPort("state"), fingers.get_input_port())

    builder.ExportInput(guard.GetInputPort("position"), "panda.position")
    builder.ExportInput(hand.get_input_port(), "gripper.command")
    builder.ExportOutput(state.get_output_port(), "panda.state_estimated")
    builder.ExportOutput(fingers.get_output_port(), "gripper.state_estimated")
    builder.ExportOutput(ee_pose.get_output_port(), "ee.X_WE")

    sources = []
    if sensors:
        frames = frame_source if frame_source is not None else OpenFrameSource(hw.gelsight)
        audio = audio_source if audio_source is not None else OpenAudioSource(hw.microphone)
        sources = [frames, audio]
        t, g, m = tactile, hw.gelsight, microphone
        camera = builder.AddNamedSystem("gelsight_camera", GelSightCamera(
            frames=frames, width=t.width, height=t.height, rate=t.rate, crop=g.crop,
            background_frames=g.background_frames, frame_timeout=g.frame_timeout,
            offset=sensor_offset))
        microphone = builder.AddNamedSystem("microphone_source", MicrophoneSource(
            audio=audio, sample_rate=m.sample_rate, window_duration=m.window_duration,
            update_rate=m.update_rate, offset=sensor_offset))
        builder.ExportOutput(camera.GetOutputPort("tactile_image"), "tactile.image")
        builder.ExportOutput(microphone.GetOutputPort("audio_window"), "audio.window")
        builder.ExportOutput(microphone.GetOutputPort("audio_chunk"), "audio.chunk")

    return lcm, sources, control_plant
