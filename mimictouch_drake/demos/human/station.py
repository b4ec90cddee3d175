"""The simulated human's demonstration diagram: a floating fingertip "hand" (no arm, no IK) holding
the peg between a GelSight-covered index finger and a soft thumb, driven by HumanDemonstrator, with
the robot's sensors (the gel on the index finger, the microphone under the hole) and a logger.

Frames, and why the demos can drive the robot. The hand's chain (x, y, z, yaw, pitch, roll) moves
the body `human_hand`, and the fingertip frame E is `human_hand` * `panda.X_HE`, exactly where the
robot's `ee.X_WE` (frame `panda_ee`) sits on `panda_hand`: between the two pads' centres, z along
the fingers. The peg starts at the same `panda.X_EP` in both hands (its top flush with the pads'
top edge, 29.6 mm along E's z; bottom 69.6 mm along it for the plain peg), and the gel
(`tactile_pad`) is on the +y finger 17.3 mm from E in both. The grips differ (the thumb is skin,
softer than the Panda's pad: it sinks about 0.4 mm more, and the peg sits about 0.4 mm towards
the thumb), which is the embodiment gap the paper's residual policy is for. The start pose of E
is the scenario's `start` with wider randomization (a person's hand varies more than a robot's
reset): +/-3 cm, 3 cm, 2 cm and +/-3, 3, 15 degrees around the same nominal pose as the robot's
+/-2 cm, 2 cm, 1 cm and +/-2, 2, 5 degrees, so the robot's starts lie inside the demos' spread.
"""

from __future__ import annotations

import copy

import numpy as np
from pydrake.geometry import CollisionFilterDeclaration
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant
from pydrake.multibody.tree import JointActuatorIndex, PdControllerGains
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, MatrixGain

from mimictouch_drake import MODELS_DIR
from mimictouch_drake.demos.human.config import HumanDemoConfig
from mimictouch_drake.demos.human.demonstrator import HumanDemonstrator
from mimictouch_drake.demos.human.style import KIND_NAMES, draw_kind, draw_style
from mimictouch_drake.panda import PEG_RADIUS, X_EP, X_HE, GraspFingerPosition, PegBottomOffset
from mimictouch_drake.scenario import Scenario
from mimictouch_drake.station import AddSensorSystems
from mimictouch_drake.systems.end_effector_pose import EndEffectorPose
from mimictouch_drake.systems.gripper_driver import GripperDriver
from mimictouch_drake.systems.sensor_logger import SensorLogger
from mimictouch_drake.world import FIXTURES, PEG_SDF, X_W_TABLE, FixturePose, StartPose

HUMAN_URDF = MODELS_DIR / "human" / "human_hand.urdf"
CHAIN_JOINTS = ["human_x", "human_y", "human_z", "human_yaw", "human_pitch", "human_roll"]
FINGER_JOINTS = ["human_finger_joint1", "human_finger_joint2"]
HAND_BODY, INDEX_BODY = "human_hand", "human_index"


def HandChainPositions(X_WE: RigidTransform) -> np.ndarray:
    """[x, y, z, yaw, pitch, roll] of the chain that puts the fingertip frame E at X_WE."""
    X_WH = X_WE @ X_HE.inverse()
    rpy = RollPitchYaw(X_WH.rotation()).vector()
    return np.concatenate([X_WH.translation(), [rpy[2], rpy[1], rpy[0]]])


def _demo_generator(seed: int) -> np.random.Generator:
    """The generator a demo draws its kind, then its style, then the seen hole from."""
    return np.random.default_rng([seed, 4])


def DemoKind(seed: int, config: HumanDemoConfig) -> str:
    """The kind of demo (KIND_NAMES) that `seed` gives under `config`, as MakeHumanStation draws it."""
    return KIND_NAMES[draw_kind(_demo_generator(seed), failure_share=config.failure_share,
                                suboptimal_share=config.suboptimal_share)]


def MakeHumanStation(scenario: Scenario, seed: int,
                     config: HumanDemoConfig) -> tuple[Diagram, dict]:
    """The human demonstration diagram; returns (diagram, info) with the drawn style and poses."""
    scenario.validate()
    config.validate()
    rng = _demo_generator(seed)
    kind = draw_kind(rng, failure_share=config.failure_share,
                     suboptimal_share=config.suboptimal_share)
    style = draw_style(rng, kind)
    start = copy.deepcopy(scenario.start)
    start.seed = int(seed)
    start.translation_range = list(config.start_translation_range)
    start.rpy_range_deg = list(config.start_rpy_range_deg)
    s2 = copy.copy(scenario)
    s2.start = start
    X_WE0 = StartPose(s2.start)
    X_WF = FixturePose(scenario.fixture)
    X_WF_seen = RigidTransform(X_WF.rotation(), X_WF.translation() + np.concatenate(
        [rng.normal(0, config.hole_noise, 2), [0.0]]))
    fixture_info = FIXTURES[scenario.fixture.name]

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(scenario.plant_config, builder)
    parser = Parser(plant)
    (hand,) = parser.AddModels(str(HUMAN_URDF))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("human_base", hand))
    (table,) = parser.AddModels(str(MODELS_DIR / "table.sdf"))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("table", table), X_W_TABLE)
    (fixture,) = parser.AddModels(str(MODELS_DIR / fixture_info.sdf))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("fixture", fixture), X_WF)
    (peg,) = parser.AddModels(str(PEG_SDF[scenario.peg]))
    plant.mutable_gravity_field().set_enabled(hand, False)  # the person holds the hand up
    for i in range(plant.num_actuators()):
        actuator = plant.get_mutable_joint_actuator(JointActuatorIndex(i))
        name = actuator.joint().name()
        if name in CHAIN_JOINTS:
            j = CHAIN_JOINTS.index(name)
            actuator.set_controller_gains(PdControllerGains(p=config.kp[j], d=config.kd[j]))
    plant.Finalize()
    bodies = [plant.get_body(i) for i in plant.GetBodyIndices(hand)]
    scene_graph.collision_filter_manager().Apply(
        CollisionFilterDeclaration().ExcludeWithin(plant.CollectRegisteredGeometries(bodies)))
    actuated = [plant.get_joint_actuator(i).joint().name() for i in plant.GetJointActuatorIndices(hand)]
    assert actuated == CHAIN_JOINTS + FINGER_JOINTS, actuated

    q0 = HandChainPositions(X_WE0)
    for name, value in zip(CHAIN_JOINTS, q0):
        plant.GetJointByName(name).set_default_positions([value])
    for name in FINGER_JOINTS:
        plant.GetJointByName(name).set_default_positions([GraspFingerPosition()])
    plant.SetDefaultFloatingBaseBodyPose(plant.GetBodyByName("peg", peg), X_WE0 @ X_EP)

    # Sensors: the GelSight gel on the index finger, the microphone at the bottom of the hole.
    tactile, microphone = AddSensorSystems(
        builder, plant, fixture, scenario, pad_frame=plant.GetFrameByName("tactile_pad", hand),
        pad_body=plant.GetBodyByName(INDEX_BODY))

    ee_pose = builder.AddNamedSystem(
        "ee_pose", EndEffectorPose(plant=plant, body=plant.GetBodyByName(HAND_BODY), X_BE=X_HE))
    builder.Connect(plant.get_body_poses_output_port(), ee_pose.get_input_port())

    demonstrator = builder.AddNamedSystem("human", HumanDemonstrator(
        X_WF_seen=X_WF_seen, X_WE_start=X_WE0, X_HE=X_HE,
        peg_bottom_offset=PegBottomOffset(scenario.peg), peg_radius=PEG_RADIUS,
        hole_radius=fixture_info.hole_radius, audio_window_size=microphone.window_size,
        style=style, rate=config.control_rate, blank_touch=config.blank_touch,
        give_up_time=config.give_up_time,
        insert_depth=min(fixture_info.hole_depth - 0.003, scenario.fixture.success_depth + 0.004)))
    builder.Connect(ee_pose.get_output_port(), demonstrator.GetInputPort("X_WE"))
    builder.Connect(tactile.GetOutputPort("pad_force"), demonstrator.GetInputPort("pad_force"))
    builder.Connect(microphone.GetOutputPort("audio_window"), demonstrator.GetInputPort("audio_window"))
    builder.Connect(demonstrator.GetOutputPort("hand_desired_state"),
                    plant.get_desired_state_input_port(hand))

    # The grip: GripperDriver on the two finger joints; the chain gets no feed-forward.
    nq = plant.num_positions(hand)
    names = plant.GetPositionNames(hand, add_model_instance_prefix=False)
    select = np.zeros((4, 2 * nq))
    for k, joint in enumerate(FINGER_JOINTS):
        i = [n.startswith(joint) for n in names].index(True)
        select[k, i] = 1.0
        select[2 + k, nq + i] = 1.0
    finger_state = builder.AddNamedSystem("finger_state", MatrixGain(select))
    builder.Connect(plant.get_state_output_port(hand), finger_state.get_input_port())
    gripper = builder.AddNamedSystem("gripper_driver", GripperDriver())
    builder.Connect(finger_state.get_output_port(), gripper.GetInputPort("state"))
    grip = builder.AddNamedSystem("grip_command", ConstantVectorSource([0.0, config.grip_force]))
    builder.Connect(grip.get_output_port(), gripper.GetInputPort("command"))
    to_actuation = np.zeros((8, 2))
    to_actuation[6, 0] = to_actuation[7, 1] = 1.0
    actuation = builder.AddNamedSystem("finger_actuation", MatrixGain(to_actuation))
    builder.Connect(gripper.GetOutputPort("finger_force"), actuation.get_input_port())
    builder.Connect(actuation.get_output_port(), plant.get_actuation_input_port(hand))

    m = scenario.microphone
    logger = builder.AddNamedSystem("sensor_logger", SensorLogger(
        audio_chunk_size=microphone.chunk_size, audio_rate=m.sample_rate,
        pose_rate=config.pose_rate, tactile_rate=scenario.tactile.rate,
        audio_chunk_rate=m.update_rate))
    builder.Connect(ee_pose.get_output_port(), logger.GetInputPort("X_WE"))
    builder.Connect(tactile.GetOutputPort("tactile_image"), logger.GetInputPort("tactile_image"))
    builder.Connect(microphone.GetOutputPort("audio_chunk"), logger.GetInputPort("audio_chunk"))
    diagram = builder.Build()
    diagram.set_name("human_demo")
    info = {"kind": KIND_NAMES[kind], "style": style, "X_WE_start": X_WE0, "X_WF": X_WF,
            "X_WF_seen": X_WF_seen}
    return diagram, info
