"""The sim-as-hardware bench in one process: the sim driver, the hardware station and the
controller on `memq://`, the hardware station's camera and microphone sources fed from the
simulated sensors through in-process queues (`SensorTap`).

`BenchDiagram` is that diagram; `BenchEpisode` runs an insertion episode through it, judged on the
simulated plant as `InsertionEpisode` judges one.
"""

from __future__ import annotations

import copy
from collections.abc import Callable

from pydrake.lcm import DrakeLcmInterface
from pydrake.systems.framework import Diagram, DiagramBuilder, System

from mimictouch_drake.bench.sim_driver import MakeSimDriver, PrimeSimDriver
from mimictouch_drake.controller import MakeController
from mimictouch_drake.hardware.audio_sources import AudioQueue
from mimictouch_drake.hardware.frame_sources import FrameQueue
from mimictouch_drake.hardware.lcm_bus import MakeLcm
from mimictouch_drake.scenario import Scenario
from mimictouch_drake.simulation import ConnectStationAndController, EpisodeResult, InsertionEpisode
from mimictouch_drake.station import MakeStation


def BenchScenario(scenario: Scenario, *, clock: str = "simulation") -> Scenario:
    """The scenario as the in-process bench runs it: one diagram on `memq://`, both ends of the
    protocol stamping and ageing messages on one `clock`: the simulation's (the default: the
    episode runs as fast as it can), or the wall clock, as the hardware station and the real
    driver do (commands older than `expire_sec` by the wall clock are then dropped)."""
    scenario = copy.deepcopy(scenario)
    scenario.hardware.panda.clock = clock
    scenario.hardware.lcm_url = "memq://"
    scenario.validate()
    return scenario


class BenchDiagram(Diagram):
    """The sim driver, the hardware station and the controller in one diagram on `memq://`, for
    `BenchScenario(scenario, clock=clock)`. Subsystems: "sim_driver" (with the simulated "station"
    inside), "station" (the hardware one), "controller", "gripper_command"."""

    def __init__(self, scenario: Scenario, *, policy: System | None = None,
                 clock: str = "simulation"):
        super().__init__()
        scenario = BenchScenario(scenario, clock=clock)
        self._lcm = MakeLcm("memq://")
        self._frames = FrameQueue()
        self._audio = AudioQueue(scenario.microphone.sample_rate)
        offset = scenario.plant_config.time_step
        builder = DiagramBuilder()
        builder.AddSystem(MakeSimDriver(
            scenario, lcm=self._lcm, lcm_interface=False, frame_queue=self._frames,
            audio_queue=self._audio, sensor_offset=offset))
        station = builder.AddSystem(MakeStation(
            scenario, hardware=True, lcm=self._lcm, frame_source=self._frames,
            audio_source=self._audio, sensor_offset=offset))
        controller = builder.AddSystem(MakeController(scenario, policy=policy))
        ConnectStationAndController(builder, station, controller, scenario)
        builder.BuildInto(self)
        self.set_name("bench")

    def get_lcm(self) -> DrakeLcmInterface:
        """The in-process LCM both ends of the protocol use."""
        return self._lcm

    def get_frame_queue(self) -> FrameQueue:
        """The queue the simulated tactile frames go through to the hardware station's camera."""
        return self._frames

    def get_audio_queue(self) -> AudioQueue:
        """The queue the simulated audio goes through to the hardware station's microphone."""
        return self._audio


class BenchEpisode(InsertionEpisode):
    """An insertion episode through the bench: the controller drives the hardware station, whose
    LCM messages drive the simulated station; judged on the simulated plant, as InsertionEpisode."""

    def __init__(self, scenario: Scenario, *, policy: System | None = None,
                 clock: str = "simulation"):
        super().__init__(BenchScenario(scenario, clock=clock), policy=policy)
        self.sim_driver = self.diagram.GetSubsystemByName("sim_driver")
        self.sim_station = self.sim_driver.GetSubsystemByName("station")
        self.station = self.diagram.GetSubsystemByName("station")
        self._primed = False

    def _MakeDiagram(self, *, policy: System | None, meshcat: None, log_sensors: bool,
                     sensors: bool) -> Diagram:
        # The bench always runs its sensors, without Meshcat or a sensor log.
        return BenchDiagram(self.scenario, policy=policy,
                            clock=self.scenario.hardware.panda.clock)

    def _SimulatedStation(self) -> Diagram:
        return self.diagram.GetSubsystemByName("sim_driver").GetSubsystemByName("station")

    def Prime(self) -> None:
        """The drivers' first status and the camera's first frame, before initialization."""
        if self._primed:
            return
        self._primed = True
        image = self.sim_station.GetOutputPort("tactile.image").Eval(
            self.sim_station.GetMyContextFromRoot(self.context))
        self.diagram.get_frame_queue().put(image.data)
        PrimeSimDriver(self.sim_driver, self.context, self.diagram.get_lcm())

    def Initialize(self) -> None:
        self.Prime()
        self.simulator.Initialize()

    def run(self, *, duration: float | None = None,
            on_step: Callable[[], None] | None = None) -> EpisodeResult:
        self.Prime()
        return super().run(duration=duration, on_step=on_step)
