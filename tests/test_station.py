"""The simulated station and the closed loop: ports, hydroelastic contact, grasp, differential IK,
the scripted insertion, the Graphviz picture and the success function."""

from __future__ import annotations

import re

import numpy as np
import pytest
from pydrake.common.value import Value
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import LeafSystem, PortDataType

from mimictouch_drake.controller import MakeController
from mimictouch_drake.panda import PegBottomOffset
from mimictouch_drake.scenario import LoadScenario
from mimictouch_drake.simulation import InsertionEpisode, MakeInsertionDiagram
from mimictouch_drake.station import MakeStation
from mimictouch_drake.success import EvaluateInsertion
from mimictouch_drake.world import FIXTURES, FixturePose, StartPose

SCENARIO_NAMES = ["Default", "Shift", "Tilt10", "Tilt20", "Tilt20Minus", "TwoStage", "Rigid", "Soft",
                  "Assembly"]
POLICY_RATE = 15.0  # Hz, the paper's; the scenarios' default

# Franka's published joint position limits (rad).
Q_MIN = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
Q_MAX = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])


class FixedActions(LeafSystem):
    """A test policy: outputs `actions[k]` during the k-th policy period, then zeros.

    .. pydrake_system::

        name: FixedActions
        input_ports:
        - X_WE
        output_ports:
        - action
    """

    def __init__(self, *, actions, rate: float = POLICY_RATE):
        super().__init__()
        self._actions = np.asarray(actions, dtype=float).reshape(-1, 6)
        self.DeclareAbstractInputPort("X_WE", Value(RigidTransform()))
        self._action = self.DeclareDiscreteState(6)
        self._index = self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / rate, 0.0, self._step)
        self.DeclareStateOutputPort("action", self._action)

    def _step(self, context, state):
        k = int(context.get_discrete_state(self._index).value()[0])
        action = self._actions[k] if k < len(self._actions) else np.zeros(6)
        state.get_mutable_vector(self._action).set_value(action)
        state.get_mutable_vector(self._index).set_value([k + 1])


def _scenario_at(name: str | None, scenario_file, start_translation, extra: str = ""):
    """`name` from the file (or the defaults), starting E exactly at `start_translation`,
    pointing down, with no randomization."""
    x, y, z = (float(v) for v in start_translation)
    text = (f"start: {{translation: [{x}, {y}, {z}], rpy_deg: [180, 0, 0], "
            "translation_range: [0, 0, 0], rpy_range_deg: [0, 0, 0]}\n" + extra)
    if name is None:
        return LoadScenario(scenario_text=text)
    return LoadScenario(filename=scenario_file, scenario_name=name, scenario_text=text)


def _rotation_angle(R: np.ndarray) -> float:
    return float(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))


def _axis_angle_matrix(axis, angle) -> np.ndarray:
    """Rodrigues' formula, independent of Drake."""
    k = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def _rpy_of(R: np.ndarray) -> np.ndarray:
    """Roll-pitch-yaw (R = Rz(y) Ry(p) Rx(r)) of R, for |pitch| < 90 degrees."""
    return np.array([np.arctan2(R[2, 1], R[2, 2]), -np.arcsin(R[2, 0]),
                     np.arctan2(R[1, 0], R[0, 0])])


class Loop:
    """Handles on one closed-loop episode: the plant, the station's X_WE, the peg."""

    def __init__(self, scenario, policy):
        self.episode = InsertionEpisode(scenario, policy=policy)
        self.simulator = self.episode.simulator
        self.plant = self.episode.plant
        self.station = self.episode.diagram.GetSubsystemByName("station")
        self.scene_graph = self.station.GetSubsystemByName("scene_graph")
        self.peg = self.plant.GetModelInstanceByName("peg")
        self.arm = self.plant.GetModelInstanceByName("panda")
        self.simulator.Initialize()

    @property
    def plant_context(self):
        return self.plant.GetMyContextFromRoot(self.simulator.get_context())

    def X_WE(self) -> RigidTransform:
        # A copy: Eval returns a reference into the cache.
        return RigidTransform(self.station.GetOutputPort("ee.X_WE").Eval(
            self.station.GetMyContextFromRoot(self.simulator.get_context())))

    def X_EP(self) -> RigidTransform:
        X_WP = self.plant.GetBodyByName("peg").EvalPoseInWorld(self.plant_context)
        return self.X_WE().inverse() @ X_WP

    def q_arm(self) -> np.ndarray:
        return self.plant.GetPositions(self.plant_context, self.arm)

    def model_of_geometry(self, geometry_id):
        frame_id = self.scene_graph.model_inspector().GetFrameId(geometry_id)
        return self.plant.GetBodyFromFrameId(frame_id).model_instance()

    def body_of_geometry(self, geometry_id):
        frame_id = self.scene_graph.model_inspector().GetFrameId(geometry_id)
        return self.plant.GetBodyFromFrameId(frame_id)

    def contact_results(self):
        return self.plant.get_contact_results_output_port().Eval(self.plant_context)


def _grasp_motion(X_EP0: RigidTransform, X_EP: RigidTransform):
    """How far the peg moved in the grasp: (distance of the peg material point that was at E's
    origin, i.e. between the pads, from E's origin; rotation angle), both relative to E."""
    moved = X_EP @ X_EP0.inverse()  # maps the grasped peg's points (in E) to where they are now
    return float(np.linalg.norm(moved.translation())), _rotation_angle(moved.rotation().matrix())


# --- Ports ------------------------------------------------------------------------


def _documented_ports():
    """The port names listed under "Exported ports" in station.py's docstring."""
    import mimictouch_drake.station as station_module
    doc = station_module.__doc__
    section = doc[doc.index("Exported ports"):].split("\n\n")[0]
    inputs_text, outputs_text = section.split("outputs:")
    pattern = r"\b([a-z]+\.[A-Za-z_]+)\b"
    return set(re.findall(pattern, inputs_text)), set(re.findall(pattern, outputs_text))


# Sizes the docstring states: vector ports by size, abstract ports by None.
DOCUMENTED_SIZES = {
    "panda.position": 7, "gripper.command": 2,  # [width m, force N]
    "panda.state_estimated": 14, "gripper.state_estimated": 4,  # q and v
    "ee.X_WE": None, "tactile.image": None, "tactile.pressure": None,
    "tactile.force": 3,  # [normal, shear_x, shear_y]
}


def test_station_exports_exactly_the_documented_ports():
    documented_inputs, documented_outputs = _documented_ports()
    assert {"panda.position", "gripper.command"} <= documented_inputs
    assert {"panda.state_estimated", "gripper.state_estimated", "ee.X_WE"} <= documented_outputs
    station = MakeStation(LoadScenario())
    inputs = {station.get_input_port(i).get_name(): station.get_input_port(i)
              for i in range(station.num_input_ports())}
    outputs = {station.get_output_port(i).get_name(): station.get_output_port(i)
               for i in range(station.num_output_ports())}
    assert set(inputs) == documented_inputs
    assert set(outputs) == documented_outputs
    for name, port in {**inputs, **outputs}.items():
        if name not in DOCUMENTED_SIZES:
            continue
        if DOCUMENTED_SIZES[name] is None:
            assert port.get_data_type() == PortDataType.kAbstractValued, name
        else:
            assert port.get_data_type() == PortDataType.kVectorValued, name
            assert port.size() == DOCUMENTED_SIZES[name], name
    context = station.CreateDefaultContext()
    assert isinstance(outputs["ee.X_WE"].Eval(context), RigidTransform)


def test_station_starts_at_the_start_pose_and_holds_it():
    # Drake style: FixValue the inputs, Eval the outputs, a short AdvanceTo.
    scenario = LoadScenario(scenario_text="start: {seed: 4}")
    station = MakeStation(scenario)
    simulator = Simulator(station)
    context = simulator.get_mutable_context()
    X_start = StartPose(scenario.start)
    X0 = station.GetOutputPort("ee.X_WE").Eval(context)
    assert np.linalg.norm(X0.translation() - X_start.translation()) < 1e-4
    assert _rotation_angle(X0.rotation().matrix().T @ X_start.rotation().matrix()) < 1e-3
    state = station.GetOutputPort("panda.state_estimated").Eval(context)
    q0 = state[:7]
    assert np.all(q0 >= Q_MIN) and np.all(q0 <= Q_MAX)
    np.testing.assert_array_equal(state[7:], np.zeros(7))
    gripper = station.GetOutputPort("gripper.state_estimated").Eval(context)
    # Both fingers closed on the 35 mm peg: each opening about radius + pad thickness.
    assert gripper[0] == pytest.approx(gripper[1], abs=1e-9)
    assert 0.0175 < gripper[0] < 0.0175 + 0.004 + 0.001

    station.GetInputPort("panda.position").FixValue(context, q0)
    station.GetInputPort("gripper.command").FixValue(context, [0.0, scenario.robot.gripper_force])
    simulator.AdvanceTo(0.3)
    X1 = station.GetOutputPort("ee.X_WE").Eval(context)
    assert np.linalg.norm(X1.translation() - X0.translation()) < 1e-3
    state = station.GetOutputPort("panda.state_estimated").Eval(context)
    np.testing.assert_allclose(state[:7], q0, atol=2e-3)  # the peg's weight is compensated
    # Holding a fixed command, the arm comes to rest (no chatter of the driver).
    assert np.linalg.norm(state[7:]) < 1e-2, f"joint velocities {state[7:]}"


# --- Hydroelastic contact in every scenario ---------------------------------------


@pytest.mark.parametrize("name", SCENARIO_NAMES)
def test_peg_fixture_contact_is_hydroelastic(scenario_file, name):
    """Lower the peg onto the fixture's top 35 mm beside the hole (on the block, the box wall or
    the plate) and look at the contact results."""
    base = LoadScenario(filename=scenario_file, scenario_name=name)
    X_WF = FixturePose(base.fixture)
    # 35 mm along the hole frame's y axis (world y for these fixtures: tilts are about y).
    p_W = X_WF @ np.array([0.0, 0.035, 0.0])
    start = p_W + [0.0, 0.0, PegBottomOffset(base.peg) + 0.003]
    scenario = _scenario_at(name, scenario_file, start)
    loop = Loop(scenario, FixedActions(actions=[[0, 0, -0.003, 0, 0, 0]] * 4))
    loop.simulator.AdvanceTo(0.8)  # the compliant arm settles in about 0.3 s after the last step

    results = loop.contact_results()
    fixture_model = loop.plant.GetBodyByName("fixture").model_instance()
    fixture_force_on_peg = np.zeros(3)
    peg_fixture_surfaces = 0
    peg_pad_surfaces = set()
    for i in range(results.num_hydroelastic_contacts()):
        info = results.hydroelastic_contact_info(i)
        surface = info.contact_surface()
        models = (loop.model_of_geometry(surface.id_M()), loop.model_of_geometry(surface.id_N()))
        if loop.peg not in models:
            continue
        other = models[1] if models[0] == loop.peg else models[0]
        # F_Ac_W acts on the body of id_M.
        F_on_peg = info.F_Ac_W().translational() * (1 if models[0] == loop.peg else -1)
        if other == fixture_model:
            assert surface.num_faces() > 0
            assert surface.total_area() > 0
            peg_fixture_surfaces += 1
            fixture_force_on_peg += F_on_peg
        else:
            other_id = surface.id_N() if models[0] == loop.peg else surface.id_M()
            peg_pad_surfaces.add(loop.body_of_geometry(other_id).name())
    assert peg_fixture_surfaces >= 1, f"{name}: no hydroelastic contact between peg and fixture"
    assert peg_pad_surfaces == {"panda_leftfinger", "panda_rightfinger"}
    # The fixture pushes the peg back out, along its surface normal (the hole frame's +z), with
    # about the compliant arm's stiffness times the push (a few newtons).
    assert fixture_force_on_peg @ X_WF.rotation().matrix()[:, 2] > 1.0

    peg_bodies = {int(i) for i in loop.plant.GetBodyIndices(loop.peg)}
    for i in range(results.num_point_pair_contacts()):
        info = results.point_pair_contact_info(i)
        assert int(info.bodyA_index()) not in peg_bodies
        assert int(info.bodyB_index()) not in peg_bodies


# --- The grasp ------------------------------------------------------------------------


def test_peg_stays_in_grasp_during_free_motion():
    """2 s of 1 cm steps around a vertical circle above the hole, touching nothing."""
    start = [0.50, 0.0, 0.22]
    steps = 30  # one revolution in 2 s at 15 Hz
    radius = 0.01 / (2 * np.sin(np.pi / steps))  # so each chord is 1 cm
    angles = -np.pi / 2 + 2 * np.pi * np.arange(steps + 1) / steps
    points = radius * np.column_stack([np.cos(angles), np.zeros(steps + 1), np.sin(angles)])
    actions = np.zeros((steps, 6))
    actions[:, :3] = np.diff(points, axis=0)
    assert np.allclose(np.linalg.norm(actions[:, :3], axis=1), 0.01)

    loop = Loop(_scenario_at(None, None, start), FixedActions(actions=actions))
    X_EP0 = loop.X_EP()
    worst_translation = worst_angle = 0.0
    lowest = np.inf
    for k in range(1, steps + 4):
        loop.simulator.AdvanceTo(k / POLICY_RATE)
        worst_translation = max(worst_translation,
                                np.linalg.norm((X_EP0.inverse() @ loop.X_EP()).translation()))
        worst_angle = max(worst_angle, _rotation_angle(
            X_EP0.rotation().matrix().T @ loop.X_EP().rotation().matrix()))
        lowest = min(lowest, loop.X_WE().translation()[2])
        # Free space: the peg touches only the two pads.
        results = loop.contact_results()
        assert results.num_point_pair_contacts() == 0
        assert results.num_hydroelastic_contacts() == 2
    assert loop.simulator.get_context().get_time() >= 2.0
    assert worst_translation < 1e-3
    assert np.degrees(worst_angle) < 1.0
    # The circle goes up from the start, away from the fixture; at 15 cm/s the compliant arm lags
    # and sags below the circle's bottom by several millimetres.
    assert lowest > start[2] - 0.01

    # Each pad squeezes the peg with about the commanded force along the finger axis.
    results = loop.contact_results()
    for i in range(2):
        F = results.hydroelastic_contact_info(i).F_Ac_W().translational()
        assert np.linalg.norm(F) == pytest.approx(LoadScenario().robot.gripper_force, rel=0.1)


def _push_onto_block(gripper_force: float):
    """E pointing down over the hole block's top, 42 mm from the hole diagonally (the peg's
    bottom face lies wholly on the flat top); the peg's bottom 3 mm above it, then 9 steps of
    3 mm down with a lead limit of 3 cm: a push of 24 mm past touching, about 10 N on the
    compliant arm. Returns the worst slip in the grasp (m): the motion
    of the peg's material between the pads relative to E. (The peg's origin, 30 mm lower, also
    swings when the peg pivots about the grasp axis; that is not slip through the pads.)"""
    hole = np.array([0.58, 0.03, 0.05])
    start = np.array([0.55, 0.0, hole[2] + PegBottomOffset("cylinder") + 0.003])
    extra = (f"fixture: {{translation: [{hole[0]}, {hole[1]}, {hole[2]}]}}\n"
             f"robot: {{gripper_force: {gripper_force}}}\ncontroller: {{max_lead: 0.03}}")
    loop = Loop(_scenario_at(None, None, start, extra),
                FixedActions(actions=[[0, 0, -0.003, 0, 0, 0]] * 9))
    X_EP0 = loop.X_EP()
    worst, touched = 0.0, False
    for k in range(1, 23):
        loop.simulator.AdvanceTo(k / POLICY_RATE)
        worst = max(worst, _grasp_motion(X_EP0, loop.X_EP())[0])
        results = loop.contact_results()
        touched |= results.num_hydroelastic_contacts() > 2
    assert touched, "the peg never reached the block"
    return worst


def test_weak_grasp_slips_when_pushed_and_default_grasp_holds():
    weak = _push_onto_block(1.0)
    default = _push_onto_block(LoadScenario().robot.gripper_force)
    assert weak > 5e-3, f"1 N grasp: the peg moved only {weak * 1e3:.2f} mm in the grasp"
    assert default < 2e-3, f"default grasp: the peg moved {default * 1e3:.2f} mm in the grasp"


def test_free_space_actions_are_applied_in_full():
    """Ten 1 cm actions along world x in free space move E by 10 cm: the convention is
    p_new = p + dp, and nothing silently shortens an action the arm can follow."""
    loop = Loop(_scenario_at(None, None, [0.45, 0.0, 0.25]),
                FixedActions(actions=[[0.01, 0, 0, 0, 0, 0]] * 10))
    X0 = loop.X_WE()
    loop.simulator.AdvanceTo(2.0)
    moved = loop.X_WE().translation() - X0.translation()
    np.testing.assert_allclose(moved, [0.10, 0.0, 0.0], atol=1e-3)


# --- Differential IK --------------------------------------------------------------------


def test_differential_ik_tracks_a_pose_change_within_joint_limits():
    """5 cm of translation and a 10 degree rotation, spread over 10 actions, in free space."""
    start = np.array([0.48, 0.02, 0.25])
    dp = 0.05 * np.array([0.6, -0.6, 0.5]) / np.linalg.norm([0.6, -0.6, 0.5])
    axis = np.array([1.0, -1.0, 2.0])
    n = 10
    step_rpy = _rpy_of(_axis_angle_matrix(axis, np.radians(10.0) / n))
    actions = np.tile(np.concatenate([dp / n, step_rpy]), (n, 1))

    scenario = _scenario_at(None, None, start)
    loop = Loop(scenario, FixedActions(actions=actions))
    X0 = loop.X_WE()
    R_target = _axis_angle_matrix(axis, np.radians(10.0)) @ X0.rotation().matrix()
    p_target = X0.translation() + dp

    q_samples = []
    t_end = 2.5
    for k in range(1, int(t_end * 100) + 1):
        loop.simulator.AdvanceTo(k / 100)
        q_samples.append(loop.q_arm())
    q_samples = np.array(q_samples)
    X = loop.X_WE()
    assert np.linalg.norm(X.translation() - X0.translation()) > 0.045  # it did move
    assert np.linalg.norm(X.translation() - p_target) < 1e-3
    assert np.degrees(_rotation_angle(X.rotation().matrix().T @ R_target)) < 0.5
    assert np.all(q_samples >= Q_MIN) and np.all(q_samples <= Q_MAX)
    # And it is settled: the arm has stopped.
    v = loop.plant.GetVelocities(loop.plant_context, loop.arm)
    assert np.linalg.norm(v) < 1e-2, f"the arm is still moving: joint velocities {v}"


# --- The scripted insertion ---------------------------------------------------------------


def _peg_bottom_in_hole(episode, scenario):
    """Depth below the rim and distance from the axis of the peg's bottom, from the plant."""
    context = episode.plant.GetMyContextFromRoot(episode.context)
    p_WB = episode.plant.GetFrameByName("peg_bottom").CalcPoseInWorld(context).translation()
    p_FB = FixturePose(scenario.fixture).inverse() @ p_WB
    return -p_FB[2], np.linalg.norm(p_FB[:2])


@pytest.mark.slow
def test_scripted_insertion_succeeds_on_default_and_fails_on_shift(scenario_file):
    default = LoadScenario(filename=scenario_file, scenario_name="Default")
    episode = InsertionEpisode(default)
    result = episode.run()
    assert result.outcome.success
    assert result.outcome.actions <= default.controller.max_actions
    depth, lateral = _peg_bottom_in_hole(episode, default)
    assert depth >= default.fixture.success_depth
    assert lateral <= FIXTURES["hole"].hole_radius
    assert result.outcome.peg_depth_m == pytest.approx(depth, abs=1e-9)

    shift = LoadScenario(filename=scenario_file, scenario_name="Shift")
    episode = InsertionEpisode(shift)
    result = episode.run()
    assert not result.outcome.success
    # The script aims 8 mm off: the peg lands on the rim and never gets deep.
    depth, _ = _peg_bottom_in_hole(episode, shift)
    assert depth < shift.fixture.success_depth
    assert result.outcome.actions > shift.controller.max_actions - 2  # it used its whole budget


# --- The Graphviz picture ------------------------------------------------------------------


def test_graphviz_names_the_systems():
    dot = MakeInsertionDiagram(LoadScenario()).GetGraphvizString(max_depth=2)
    for name in ("plant", "scene_graph", "panda_driver", "pose_target_integrator",
                 "differential_ik", "station", "controller"):
        assert f"name={name}\n" in dot or f"name={name}<" in dot, name


# --- The success function -------------------------------------------------------------------


X_WF_TILTED = RigidTransform(RotationMatrix(_axis_angle_matrix([0, 1, 0], np.radians(20))),
                             [0.55, 0.0, 0.05])
X_EP_GRASPED = RigidTransform(RotationMatrix(_axis_angle_matrix([1, 0, 0], np.pi)),
                              [0.0, 0.0, 0.03])


def _evaluate(*, depth=0.035, lateral=(0.005, 0.0), X_EP=X_EP_GRASPED, actions=40,
              X_WF=X_WF_TILTED):
    p_FB = np.array([lateral[0], lateral[1], -depth])
    return EvaluateInsertion(X_WF=X_WF, p_WB=X_WF @ p_FB, X_EP=X_EP, X_EP_grasped=X_EP_GRASPED,
                             hole_radius=0.02, success_depth=0.03, actions=actions,
                             max_actions=100)


def test_success_when_deep_inside_and_in_grasp():
    outcome = _evaluate()
    assert outcome.success and outcome.in_grasp
    assert outcome.peg_depth_m == pytest.approx(0.035)
    assert outcome.lateral_offset_m == pytest.approx(0.005)
    assert outcome.actions == 40
    assert _evaluate(actions=100).success


def test_depth_is_measured_along_the_tilted_hole_axis():
    # 35 mm straight down in world from a 20-degree tilted rim is only 35 cos(20) = 32.9 mm deep
    # along the axis, and 12 mm off it.
    p_WB = X_WF_TILTED.translation() + [0, 0, -0.035]
    outcome = EvaluateInsertion(X_WF=X_WF_TILTED, p_WB=p_WB, X_EP=X_EP_GRASPED,
                                X_EP_grasped=X_EP_GRASPED, hole_radius=0.02,
                                success_depth=0.03, actions=1, max_actions=100)
    assert outcome.peg_depth_m == pytest.approx(0.035 * np.cos(np.radians(20)))
    assert outcome.lateral_offset_m == pytest.approx(0.035 * np.sin(np.radians(20)))
    assert outcome.success


@pytest.mark.parametrize("kwargs, in_grasp", [
    (dict(depth=0.02), True),  # too shallow
    (dict(depth=-0.01), True),  # above the rim
    (dict(lateral=(0.015, 0.015)), True),  # 21 mm from the axis: outside the hole
    (dict(X_EP=RigidTransform([0.0, 0.0, 0.02]) @ X_EP_GRASPED), False),  # slid 20 mm
    (dict(X_EP=RigidTransform(RotationMatrix(_axis_angle_matrix([0, 1, 0], np.radians(30))),
                              [0, 0, 0]) @ X_EP_GRASPED), False),  # tilted 30 degrees in the grasp
    (dict(actions=101), True),  # too many actions
])
def test_failure_cases(kwargs, in_grasp):
    outcome = _evaluate(**kwargs)
    assert not outcome.success
    assert outcome.in_grasp == in_grasp


def test_residual_actions_never_exceed_their_limits(scenario_file):
    """A residual policy that asks for 5 cm and 30 degrees per step moves the arm no further than
    the offline action plus the paper's limits (0.15 cm per axis, 3 degrees per angle)."""
    from pydrake.systems.framework import LeafSystem

    from mimictouch_drake.systems.action_composer import (RESIDUAL_ROTATION_LIMIT,
                                                          RESIDUAL_TRANSLATION_LIMIT)

    class Greedy(LeafSystem):
        def __init__(self):
            super().__init__()
            self.DeclareAbstractInputPort("X_WE", Value(RigidTransform()))
            self.DeclareVectorOutputPort(
                "action", 6, lambda c, o: o.SetFromVector([0.05, -0.05, 0.05, 0.5, -0.5, 0.5]))

    scenario = LoadScenario(filename=scenario_file, scenario_name="Default")
    controller = MakeController(scenario, policy=FixedActions(actions=np.zeros(6)), residual=Greedy())
    context = controller.CreateDefaultContext()
    controller.GetInputPort("ee.X_WE").FixValue(context, RigidTransform())
    action = controller.GetOutputPort("action").Eval(context)
    np.testing.assert_allclose(action[:3], [RESIDUAL_TRANSLATION_LIMIT, -RESIDUAL_TRANSLATION_LIMIT,
                                            RESIDUAL_TRANSLATION_LIMIT])
    np.testing.assert_allclose(action[3:], [RESIDUAL_ROTATION_LIMIT, -RESIDUAL_ROTATION_LIMIT,
                                            RESIDUAL_ROTATION_LIMIT])
