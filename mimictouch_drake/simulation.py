"""The closed loop: station + controller, run as one episode and judged by the success function."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

from pydrake.geometry import Meshcat
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import Context, Diagram, DiagramBuilder, System
from pydrake.systems.primitives import ConstantVectorSource

from mimictouch_drake.controller import MakeController
from mimictouch_drake.data.raw_streams import RawStreams
from mimictouch_drake.panda import FINGER_BODIES, X_EP, X_HE
from mimictouch_drake.scenario import RolloutScenario, Scenario
from mimictouch_drake.station import MakeStation, SetDefaultStart
from mimictouch_drake.success import EvaluateInsertion, InsertionOutcome
from mimictouch_drake.systems.contact_force_on_body import ContactForceOnBody
from mimictouch_drake.systems.sensor_logger import SensorLogger
from mimictouch_drake.world import FIXTURES, ComputeStartState, FixturePose


def ConnectStationAndController(builder: DiagramBuilder, station: Diagram, controller: Diagram,
                                scenario: Scenario) -> None:
    """Closes the loop: the station's pose and arm state into the controller, its joint
    commands back, and a constant grasp (`robot.gripper_force`) as the gripper command."""
    grip = builder.AddNamedSystem(
        "gripper_command", ConstantVectorSource([0.0, scenario.robot.gripper_force]))
    builder.Connect(station.GetOutputPort("ee.X_WE"), controller.GetInputPort("ee.X_WE"))
    builder.Connect(station.GetOutputPort("panda.state_estimated"),
                    controller.GetInputPort("panda.state_estimated"))
    builder.Connect(controller.GetOutputPort("panda.position"),
                    station.GetInputPort("panda.position"))
    builder.Connect(grip.get_output_port(), station.GetInputPort("gripper.command"))


CONTROLLER_INPUTS = ("ee.X_WE", "panda.state_estimated")


def _ConnectPolicyInputs(builder: DiagramBuilder, station: Diagram, controller: Diagram) -> None:
    """The policy's other inputs: station outputs of the same name, or `contact_force`, the
    environment's force on the peg (what an operator guiding the arm by hand feels)."""
    for i in range(controller.num_input_ports()):
        name = controller.get_input_port(i).get_name()
        if name in CONTROLLER_INPUTS:
            continue
        if station.HasOutputPort(name):
            builder.Connect(station.GetOutputPort(name), controller.GetInputPort(name))
        elif name == "residual.command":  # the RL environment's action (policies/residual)
            builder.ExportInput(controller.GetInputPort(name), name)
        elif name == "contact_force":
            plant = station.GetSubsystemByName("plant")
            fingers = [plant.GetBodyByName(b) for b in FINGER_BODIES]
            felt = builder.AddNamedSystem("peg_contact_force", ContactForceOnBody(
                plant=plant, body=plant.GetBodyByName("peg"), ignore_bodies=fingers))
            builder.Connect(station.GetOutputPort("plant.contact_results"),
                            felt.GetInputPort("contact_results"))
            builder.Connect(felt.get_output_port(), controller.GetInputPort(name))
        else:
            raise ValueError(f"the policy's input '{name}' is neither a station output nor "
                             "contact_force")


def MakeInsertionDiagram(scenario: Scenario, *, policy: System | None = None,
                         meshcat: Meshcat | None = None, log_sensors: bool = False,
                         sensors: bool = True, residual: System | None = None) -> Diagram:
    """The station wired to the controller (the scripted insertion unless `policy` is given; the
    `residual` policy, if any, on top), with a SensorLogger named "sensor_logger" recording pose,
    touch and sound if `log_sensors`."""
    builder = DiagramBuilder()
    controller = builder.AddSystem(MakeController(scenario, policy=policy, residual=residual))
    haptics = controller.HasInputPort("contact_force")
    station = builder.AddSystem(MakeStation(scenario, meshcat=meshcat, sensors=sensors,
                                            export_contact_results=haptics))
    ConnectStationAndController(builder, station, controller, scenario)
    _ConnectPolicyInputs(builder, station, controller)
    if log_sensors:
        m = scenario.microphone
        logger = builder.AddNamedSystem("sensor_logger", SensorLogger(
            audio_chunk_size=round(m.sample_rate / m.update_rate), audio_rate=m.sample_rate,
            tactile_rate=scenario.tactile.rate, audio_chunk_rate=m.update_rate))
        for station_port, logger_port in (("ee.X_WE", "X_WE"), ("tactile.image", "tactile_image"),
                                          ("audio.chunk", "audio_chunk")):
            builder.Connect(station.GetOutputPort(station_port), logger.GetInputPort(logger_port))
    diagram = builder.Build()
    diagram.set_name("insertion")
    return diagram


@dataclass
class EpisodeResult:
    outcome: InsertionOutcome
    sim_time_s: float
    wall_time_s: float

    @property
    def realtime_factor(self) -> float:
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else float("inf")

    def summary(self) -> dict:
        o = self.outcome
        return {"success": o.success, "peg_depth_m": o.peg_depth_m, "actions": o.actions,
                "sim_time_s": self.sim_time_s, "wall_time_s": self.wall_time_s,
                "realtime_factor": self.realtime_factor}


class InsertionEpisode:
    """One episode: builds the diagram and a simulator, steps at the policy rate, judges success.
    `Reset(seed)` makes it a new episode on the same diagram (a rollout worker's next seed, the
    residual environment's next episode)."""

    def __init__(self, scenario: Scenario, *, policy: System | None = None,
                 meshcat: Meshcat | None = None,
                 log_sensors: bool = False, sensors: bool = True,
                 residual: System | None = None):
        self.scenario = scenario
        self._residual = residual  # the residual policy on top of `policy` (None: zero)
        self.diagram = self._MakeDiagram(policy=policy, meshcat=meshcat, log_sensors=log_sensors,
                                         sensors=sensors)
        self.simulator = Simulator(self.diagram)
        ApplySimulatorConfig(scenario.simulator_config, self.simulator)
        self.plant = self._SimulatedStation().GetSubsystemByName("plant")
        self._controller = self.diagram.GetSubsystemByName("controller")
        self._X_WF = FixturePose(scenario.fixture)
        self._info = FIXTURES[scenario.fixture.name]

    def _MakeDiagram(self, *, policy: System | None, meshcat: Meshcat | None,
                     log_sensors: bool, sensors: bool) -> Diagram:
        """The episode's diagram (a subclass may build another around the same plant)."""
        return MakeInsertionDiagram(self.scenario, policy=policy, meshcat=meshcat,
                                    log_sensors=log_sensors, sensors=sensors,
                                    residual=self._residual)

    def _SimulatedStation(self) -> Diagram:
        """The simulated station inside the diagram, whose plant judges the episode."""
        return self.diagram.GetSubsystemByName("station")

    def Reset(self, seed: int) -> None:
        """Puts the episode back where a new one of `RolloutScenario(scenario, seed)` starts, on
        the same diagram and simulator: the plant's default start is the arm, the hand and the
        peg at the start drawn with `seed` (nothing else in the diagram depends on the start),
        the context is set to its defaults at time 0, and the sensor log (if any) is emptied.
        `run` initializes the simulator from there."""
        self.scenario = RolloutScenario(self.scenario, seed)
        SetDefaultStart(self.plant, ComputeStartState(self.scenario.start, self.scenario.robot))
        context = self.simulator.get_mutable_context()
        self.diagram.SetDefaultContext(context)
        context.SetTime(0.0)
        if self.diagram.HasSubsystemNamed("sensor_logger"):
            logger = self.diagram.GetSubsystemByName("sensor_logger")
            logger.Clear(logger.GetMyContextFromRoot(context))

    @property
    def context(self) -> Context:
        return self.simulator.get_context()

    def streams(self) -> RawStreams:
        """The pose, tactile and audio streams recorded so far (needs `log_sensors=True`)."""
        if not self.diagram.HasSubsystemNamed("sensor_logger"):
            raise RuntimeError("InsertionEpisode: built without log_sensors=True; nothing recorded")
        logger = self.diagram.GetSubsystemByName("sensor_logger")
        return logger.Streams(logger.GetMyContextFromRoot(self.context))

    def outcome(self) -> InsertionOutcome:
        plant_context = self.plant.GetMyContextFromRoot(self.context)
        frame_B = self.plant.GetFrameByName("peg_bottom")
        p_WB = frame_B.CalcPoseInWorld(plant_context).translation()
        X_WP = self.plant.GetBodyByName("peg").EvalPoseInWorld(plant_context)
        X_WH = self.plant.GetBodyByName("panda_hand").EvalPoseInWorld(plant_context)
        X_EP_now = (X_WH @ X_HE).inverse() @ X_WP
        count = self._controller.GetOutputPort("action_count").Eval(
            self._controller.GetMyContextFromRoot(self.context))[0]
        return EvaluateInsertion(
            X_WF=self._X_WF, p_WB=p_WB, X_EP=X_EP_now, X_EP_grasped=X_EP,
            hole_radius=self._info.hole_radius, success_depth=self.scenario.fixture.success_depth,
            actions=int(count), max_actions=self.scenario.controller.max_actions)

    def run(self, *, duration: float | None = None,
            on_step: Callable[[], None] | None = None) -> EpisodeResult:
        """Runs until success or `max_actions` (or for `duration` seconds when given), one policy
        period at a time; `on_step()`, when given, is called after each period."""
        c = self.scenario.controller
        period = 1.0 / c.policy_rate
        t_end = duration if duration is not None else (c.max_actions + 1) * period
        start = time.perf_counter()
        self.simulator.Initialize()
        outcome = self.outcome()
        step = 0
        while self.context.get_time() < t_end - 1e-9:
            # to k periods, not the time plus a period: the sum drifts off the policy's event
            # times (after 34 steps at 15 Hz it passes one, so a period held two ticks)
            step += 1
            self.simulator.AdvanceTo(min(step * period, t_end))
            if on_step is not None:
                on_step()
            outcome = self.outcome()
            if outcome.success and duration is None:
                break
        return EpisodeResult(outcome, self.context.get_time(), time.perf_counter() - start)
