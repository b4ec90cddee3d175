"""The sim driver: the simulated station behind the Franka drivers' LCM protocol.

`MakeSimDriver` wraps the simulated station so that it consumes `lcmt_panda_command` on
PANDA_COMMAND and `lcmt_schunk_wsg_command` on PANDA_HAND_COMMAND, and publishes
`lcmt_panda_status` on PANDA_STATUS and `lcmt_schunk_wsg_status` on PANDA_HAND_STATUS, as Drake's
Franka and Franka hand drivers do. `mimictouch sim-driver` runs it as its own process
(`RunSimDriver`); `bench/episode.py` runs it in one process with the hardware station.
"""

from __future__ import annotations

import time

import numpy as np
from drake import (lcmt_panda_command, lcmt_panda_status, lcmt_schunk_wsg_command,
                   lcmt_schunk_wsg_status)
from pydrake.lcm import DrakeLcmInterface
from pydrake.manipulation import SchunkWsgCommandReceiver, SchunkWsgStatusSender
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import Context, Diagram, DiagramBuilder
from pydrake.systems.lcm import LcmInterfaceSystem, LcmPublisherSystem, LcmSubscriberSystem
from pydrake.systems.primitives import MatrixGain, Multiplexer

from mimictouch_drake.bench.sensor_tap import SensorTap
from mimictouch_drake.bench.sim_panda_driver import SimPandaDriver
from mimictouch_drake.hardware.audio_sources import AudioQueue
from mimictouch_drake.hardware.frame_sources import FrameQueue
from mimictouch_drake.hardware.lcm_bus import MakeLcm
from mimictouch_drake.scenario import Scenario
from mimictouch_drake.station import MakeStation

# The finger joints' [q1, q2, v1, v2] as the hand's [width, width rate].
FINGERS_TO_WIDTH = np.array([[1.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 1.0]])


def MakeSimDriver(scenario: Scenario, *, lcm: DrakeLcmInterface, lcm_interface: bool = True,
                  frame_queue: FrameQueue | None = None, audio_queue: AudioQueue | None = None,
                  sensor_offset: float = 0.0) -> Diagram:
    """The simulated station ("station") and the drivers' side of the LCM protocol, as a
    Diagram named "sim_driver" with no ports. With `frame_queue` and `audio_queue` a SensorTap
    feeds them the simulated tactile frames and audio chunks (at `sensor_offset`). Add an
    LcmInterfaceSystem (`lcm_interface`) unless another system in the same diagram pumps `lcm`."""
    panda, bench = scenario.hardware.panda, scenario.hardware.sim_driver
    builder = DiagramBuilder()
    station = builder.AddSystem(MakeStation(scenario, hardware=False))
    if lcm_interface:
        builder.AddNamedSystem("lcm_interface", LcmInterfaceSystem(lcm))

    commands = builder.AddNamedSystem("panda_command_subscriber", LcmSubscriberSystem.Make(
        channel=panda.command_channel, lcm_type=lcmt_panda_command, lcm=lcm))
    driver = builder.AddNamedSystem("sim_panda_driver", SimPandaDriver(
        period=scenario.plant_config.time_step, expire_sec=panda.expire_sec, clock=panda.clock))
    status = builder.AddNamedSystem("panda_status_publisher", LcmPublisherSystem.Make(
        channel=panda.status_channel, lcm_type=lcmt_panda_status, lcm=lcm,
        publish_period=bench.status_period))
    builder.Connect(commands.get_output_port(), driver.GetInputPort("lcmt_panda_command"))
    builder.Connect(station.GetOutputPort("panda.state_estimated"), driver.GetInputPort("state"))
    builder.Connect(driver.GetOutputPort("position"), station.GetInputPort("panda.position"))
    builder.Connect(driver.GetOutputPort("lcmt_panda_status"), status.get_input_port())

    hand_commands = builder.AddNamedSystem("hand_command_subscriber", LcmSubscriberSystem.Make(
        channel=panda.hand_command_channel, lcm_type=lcmt_schunk_wsg_command, lcm=lcm,
        use_cpp_serializer=True))
    hand = builder.AddNamedSystem("hand_command_receiver", SchunkWsgCommandReceiver(
        initial_position=0.0, initial_force=scenario.robot.gripper_force))
    grip = builder.AddNamedSystem("gripper_command", Multiplexer([1, 1]))
    builder.Connect(hand_commands.get_output_port(), hand.get_input_port(0))
    builder.Connect(hand.GetOutputPort("position"), grip.get_input_port(0))
    builder.Connect(hand.GetOutputPort("force_limit"), grip.get_input_port(1))
    builder.Connect(grip.get_output_port(), station.GetInputPort("gripper.command"))
    width = builder.AddNamedSystem("hand_width", MatrixGain(FINGERS_TO_WIDTH))
    hand_status = builder.AddNamedSystem("hand_status_sender", SchunkWsgStatusSender())
    hand_publisher = builder.AddNamedSystem("hand_status_publisher", LcmPublisherSystem.Make(
        channel=panda.hand_status_channel, lcm_type=lcmt_schunk_wsg_status, lcm=lcm,
        publish_period=bench.hand_status_period, use_cpp_serializer=True))
    builder.Connect(station.GetOutputPort("gripper.state_estimated"), width.get_input_port())
    builder.Connect(width.get_output_port(), hand_status.get_input_port(0))
    builder.Connect(hand_status.get_output_port(), hand_publisher.get_input_port())

    if frame_queue is not None or audio_queue is not None:
        m = scenario.microphone
        tap = builder.AddNamedSystem("sensor_tap", SensorTap(
            frame_queue=frame_queue, audio_queue=audio_queue, tactile_rate=scenario.tactile.rate,
            audio_rate=m.update_rate, audio_chunk_size=round(m.sample_rate / m.update_rate),
            offset=sensor_offset))
        builder.Connect(station.GetOutputPort("tactile.image"), tap.GetInputPort("tactile_image"))
        builder.Connect(station.GetOutputPort("audio.chunk"), tap.GetInputPort("audio_chunk"))
    diagram = builder.Build()
    diagram.set_name("sim_driver")
    return diagram


def PrimeSimDriver(sim_driver: Diagram, root_context: Context, lcm: DrakeLcmInterface) -> None:
    """Publishes the first status messages before initialization (the real drivers are already
    running when the controller starts) and delivers them, so the hardware station's subscribers
    start from the simulated start state."""
    for name in ("panda_status_publisher", "hand_status_publisher"):
        publisher = sim_driver.GetSubsystemByName(name)
        publisher.ForcedPublish(publisher.GetMyContextFromRoot(root_context))
    lcm.HandleSubscriptions(0)


def RunSimDriver(scenario: Scenario, *, lcm_url: str, duration: float = float("inf"),
                 realtime_rate: float = 1.0, graphviz: str | None = None) -> dict:
    """Runs the sim driver as its own process's diagram on `lcm_url` until `duration` (or
    Ctrl-C), paced at `realtime_rate`; returns what went over the bus."""
    lcm = MakeLcm(lcm_url)
    diagram = MakeSimDriver(scenario, lcm=lcm)
    if graphviz:
        from mimictouch_drake.graphviz import WriteDiagramPicture

        WriteDiagramPicture(diagram, graphviz)
    seen = {"status": 0}
    lcm.Subscribe(scenario.hardware.panda.status_channel,
                  lambda data: seen.__setitem__("status", seen["status"] + 1))
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator_config, simulator)
    simulator.set_target_realtime_rate(realtime_rate)
    start = time.perf_counter()
    simulator.Initialize()
    try:
        simulator.AdvanceTo(duration)
    except KeyboardInterrupt:
        pass
    lcm.HandleSubscriptions(0)
    context = simulator.get_context()
    driver = diagram.GetSubsystemByName("sim_panda_driver")
    applied, expired = driver.GetOutputPort("counts").Eval(driver.GetMyContextFromRoot(context))
    return {"sim_time_s": context.get_time(), "wall_time_s": time.perf_counter() - start,
            "status_messages": seen["status"], "commands_applied": int(applied),
            "commands_expired": int(expired)}
