"""MakeStation: the simulated insertion station as one Drake Diagram.

A Panda with our hand (a GelSight-sized compliant pad on one finger, a plain compliant pad on the
other) holds a compliant peg by friction over a rigid hydroelastic fixture on a table. The arm is
position-controlled by a joint-impedance driver with gravity compensation, as the Panda's own
controller is (the plant's PD-controlled actuators, integrated implicitly by SAP); the gripper
squeezes with a commanded force.

Exported ports (the same names in simulation and on hardware):
  inputs:  panda.position (7 joint positions, rad), gripper.command ([width m, force N])
  outputs: panda.state_estimated (7 q + 7 v), gripper.state_estimated (2 q + 2 v), ee.X_WE,
           tactile.image (ImageRgb8U, 15 Hz), audio.window (the latest 0.5 s at 44.1 kHz, every
           1/15 s), audio.chunk (the newest 1/15 s of audio)
The simulation's ground truth that no hardware gives, the pad's pressure map and contact force,
is on the `tactile_sensor` subsystem's `pressure_map` and `pad_force` outputs.

`MakeStation(scenario, hardware=True)` (or `hardware: {enabled: true}` in the scenario) builds the
hardware station instead (`mimictouch_drake.hardware.station.HardwareStation`): the Panda and its hand over LCM
with Drake's Franka drivers, a GelSight Mini camera and a contact microphone, behind the same
port names, types and sizes.
"""

from __future__ import annotations

import numpy as np
from pydrake.geometry import (CollisionFilterDeclaration, Meshcat, MeshcatVisualizer,
                              MeshcatVisualizerParams, Role)
from pydrake.lcm import DrakeLcmInterface
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant
from pydrake.multibody.tree import (Frame, JointActuatorIndex, ModelInstanceIndex,
                                    PdControllerGains, RigidBody)
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import StateInterpolatorWithDiscreteDerivative

from mimictouch_drake import MODELS_DIR
from mimictouch_drake.hardware.audio_sources import AudioSource
from mimictouch_drake.hardware.frame_sources import FrameSource
from mimictouch_drake.hardware.station import HardwareStation
from mimictouch_drake.panda import (ARM_JOINTS, EE_FRAME, FINGER_BODIES, HAND_BODY,
                                    TACTILE_PAD_FRAME, X_EP, X_HE, AddPanda, MakeArmControlPlant)
from mimictouch_drake.scenario import Scenario
from mimictouch_drake.sensors.microphone.microphone import ContactMicrophone
from mimictouch_drake.sensors.tactile.sensor import TactileSensor
from mimictouch_drake.systems.end_effector_pose import EndEffectorPose
from mimictouch_drake.systems.gripper_driver import GripperDriver
from mimictouch_drake.systems.payload_gravity_compensation import PayloadGravityCompensation
from mimictouch_drake.world import (FIXTURES, PEG_SDF, X_W_TABLE, ComputeStartState, FixturePose,
                                    StartState)

# Where Meshcat's camera looks from, relative to the point between the hole and the start pose:
# in front of the robot and to its right, a little above the hand, so that the hand, the peg and
# the hole fill the view (Meshcat's own default shows the arm small in the distance).
CAMERA_OFFSET = np.array([0.38, -0.32, 0.12])  # m, world axes


def FrameTaskInMeshcat(meshcat: Meshcat, scenario: Scenario) -> None:
    """Points Meshcat's camera at the hand and the hole of `scenario` (replays open framed so)."""
    target = 0.5 * (np.asarray(scenario.fixture.translation) + np.asarray(scenario.start.translation))
    meshcat.SetCameraPose(target + CAMERA_OFFSET, target)


def _exclude_robot_self_collisions(plant, scene_graph, instances) -> None:
    bodies = [plant.get_body(i) for m in instances for i in plant.GetBodyIndices(m)]
    robot = plant.CollectRegisteredGeometries(bodies)
    scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeWithin(robot))


def AddSensorSystems(builder: DiagramBuilder, plant: MultibodyPlant, fixture: ModelInstanceIndex,
                     scenario: Scenario, *, pad_frame: Frame,
                     pad_body: RigidBody) -> tuple[TactileSensor, ContactMicrophone]:
    """Adds and connects the tactile sensor on `pad_body`'s gel (frame `pad_frame`) and the
    contact microphone at the base of the hole of `fixture`; returns (tactile, microphone)."""
    tactile = builder.AddNamedSystem("tactile_sensor", TactileSensor(
        plant=plant, pad_frame=pad_frame,
        pad_geometries=plant.GetCollisionGeometriesForBody(pad_body), config=scenario.tactile))
    builder.Connect(plant.get_contact_results_output_port(), tactile.GetInputPort("contact_results"))
    builder.Connect(plant.get_body_poses_output_port(), tactile.GetInputPort("body_poses"))
    p_WM = FixturePose(scenario.fixture) @ np.array(
        [0.0, 0.0, -FIXTURES[scenario.fixture.name].hole_depth])
    microphone = builder.AddNamedSystem("contact_microphone", ContactMicrophone(
        plant=plant, fixture_bodies=[plant.GetBodyByName("fixture", fixture).index()], p_WM=p_WM,
        config=scenario.microphone))
    for name, port in (("contact_results", plant.get_contact_results_output_port()),
                       ("body_poses", plant.get_body_poses_output_port()),
                       ("body_spatial_velocities", plant.get_body_spatial_velocities_output_port())):
        builder.Connect(port, microphone.GetInputPort(name))
    return tactile, microphone


def _AddSensors(builder, plant, fixture, scenario: Scenario):
    """The robot's sensors (the gel on the left pad), with the station's sensor ports."""
    tactile, microphone = AddSensorSystems(
        builder, plant, fixture, scenario, pad_frame=plant.GetFrameByName(TACTILE_PAD_FRAME),
        pad_body=plant.GetBodyByName(FINGER_BODIES[0]))
    builder.ExportOutput(tactile.GetOutputPort("tactile_image"), "tactile.image")
    builder.ExportOutput(microphone.GetOutputPort("audio_window"), "audio.window")
    builder.ExportOutput(microphone.GetOutputPort("audio_chunk"), "audio.chunk")


def SetDefaultStart(plant: MultibodyPlant, start: StartState) -> None:
    """Makes `start` the plant's default configuration: the arm's joints, the fingers and the
    grasped peg (what a new context, or `SetDefaultContext`, starts from)."""
    plant.SetDefaultPositions(plant.GetJointByName(ARM_JOINTS[0]).model_instance(), start.q_arm)
    plant.SetDefaultPositions(plant.GetBodyByName(HAND_BODY).model_instance(),
                              [start.finger_q, start.finger_q])
    plant.SetDefaultFloatingBaseBodyPose(plant.GetBodyByName("peg"), start.X_WE @ X_EP)


def MakeStation(scenario: Scenario, *, meshcat: Meshcat | None = None, sensors: bool = True,
                export_contact_results: bool = False, hardware: bool | None = None,
                lcm: DrakeLcmInterface | None = None, frame_source: FrameSource | None = None,
                audio_source: AudioSource | None = None, sensor_offset: float = 0.0) -> Diagram:
    """Builds the simulated station for `scenario` (see the module docstring for its ports).

    `sensors=False` leaves out the tactile sensor and the microphone (and their ports), for
    measuring what they cost. `export_contact_results=True` also exports the plant's contact
    results as `plant.contact_results`, a simulation-only port (for what a simulated operator
    feels), so it is off by default and the port set stays that of the hardware station.

    `hardware=True` (default: `scenario.hardware.enabled`) builds the `HardwareStation` instead,
    with `lcm`, `frame_source`, `audio_source` and `sensor_offset` (see HardwareStation);
    those apply to the hardware station only. `meshcat` is not used on hardware.
    """
    if hardware is None:
        hardware = scenario.hardware.enabled
    if hardware:
        scenario.validate()
        return HardwareStation(hardware=scenario.hardware, robot=scenario.robot,
                               tactile=scenario.tactile, microphone=scenario.microphone,
                               sensors=sensors, lcm=lcm, frame_source=frame_source,
                               audio_source=audio_source, sensor_offset=sensor_offset)
    given = [name for name, value in (("lcm", lcm), ("frame_source", frame_source),
                                      ("audio_source", audio_source)) if value is not None]
    given += ["sensor_offset"] if sensor_offset else []
    if given:
        raise TypeError(f"MakeStation: {given} apply to hardware=True only")
    scenario.validate()
    start = ComputeStartState(scenario.start, scenario.robot)
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(scenario.plant_config, builder)
    arm, hand = AddPanda(plant, model=scenario.robot.model)
    parser = Parser(plant)
    (table,) = parser.AddModels(str(MODELS_DIR / "table.sdf"))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("table", table), X_W_TABLE)
    (fixture,) = parser.AddModels(str(MODELS_DIR / FIXTURES[scenario.fixture.name].sdf))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("fixture", fixture),
                     FixturePose(scenario.fixture))
    (peg,) = parser.AddModels(str(PEG_SDF[scenario.peg]))
    # Franka's controller compensates the gravity of its own links and hand (and of a configured
    # load: the payload compensation below).
    gravity = plant.mutable_gravity_field()
    gravity.set_enabled(arm, False)
    gravity.set_enabled(hand, False)
    for i in range(plant.num_actuators()):  # GetJointActuatorIndices(arm) is empty before Finalize
        actuator = plant.get_mutable_joint_actuator(JointActuatorIndex(i))
        if actuator.model_instance() == arm:
            j = ARM_JOINTS.index(actuator.joint().name())
            actuator.set_controller_gains(PdControllerGains(p=scenario.robot.kp[j],
                                                            d=scenario.robot.kd[j]))
    plant.Finalize()
    _exclude_robot_self_collisions(plant, scene_graph, [arm, hand])

    SetDefaultStart(plant, start)

    # The arm's position driver: the command, interpolated into a desired state (positions and
    # their rates), drives the plant's PD-controlled actuators (joint impedance, integrated
    # implicitly by SAP, torques within the published effort limits).
    robot = scenario.robot
    interpolator = builder.AddNamedSystem(
        "panda_driver",
        StateInterpolatorWithDiscreteDerivative(7, robot.command_period,
                                                suppress_initial_transient=True))
    builder.Connect(interpolator.get_output_port(), plant.get_desired_state_input_port(arm))

    # The peg's weight, as Franka's controller carries a configured load.
    peg_body = plant.GetBodyByName("peg", peg)
    control_plant = MakeArmControlPlant(model=robot.model)
    payload = builder.AddNamedSystem("payload_compensation", PayloadGravityCompensation(
        control_plant=control_plant, frame_E=control_plant.GetFrameByName(EE_FRAME),
        mass=peg_body.default_mass(), p_EP=X_EP @ peg_body.default_com(),
        period=robot.command_period))
    builder.Connect(plant.get_state_output_port(arm), payload.get_input_port())
    builder.Connect(payload.get_output_port(), plant.get_actuation_input_port(arm))

    gripper = builder.AddNamedSystem("gripper_driver", GripperDriver())
    builder.Connect(plant.get_state_output_port(hand), gripper.GetInputPort("state"))
    builder.Connect(gripper.GetOutputPort("finger_force"), plant.get_actuation_input_port(hand))

    ee_pose = builder.AddNamedSystem(
        "ee_pose", EndEffectorPose(plant=plant, body=plant.GetBodyByName(HAND_BODY), X_BE=X_HE))
    builder.Connect(plant.get_body_poses_output_port(), ee_pose.get_input_port())

    if sensors:
        _AddSensors(builder, plant, fixture, scenario)
    if export_contact_results:
        builder.ExportOutput(plant.get_contact_results_output_port(), "plant.contact_results")

    builder.ExportInput(interpolator.get_input_port(), "panda.position")
    builder.ExportInput(gripper.GetInputPort("command"), "gripper.command")
    builder.ExportOutput(plant.get_state_output_port(arm), "panda.state_estimated")
    builder.ExportOutput(plant.get_state_output_port(hand), "gripper.state_estimated")
    builder.ExportOutput(ee_pose.get_output_port(), "ee.X_WE")

    if meshcat is not None:
        MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat,
                                       MeshcatVisualizerParams(role=Role.kIllustration))
        FrameTaskInMeshcat(meshcat, scenario)
    diagram = builder.Build()
    diagram.set_name("station")
    return diagram
