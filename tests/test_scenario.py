"""Scenario loading and validation, the seeded start pose, and the delta-pose action convention."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from mimictouch_drake.actions import ApplyDeltaPose, DeltaPoseBetween
from mimictouch_drake.scenario import LoadScenario, Scenario, ScenarioError
from mimictouch_drake.world import FIXTURES, FixturePose, StartPose

SHIFTS = {"Shift": [0.008, 0, 0], "ShiftMinusX": [-0.008, 0, 0], "ShiftPlusY": [0, 0.008, 0],
          "ShiftMinusY": [0, -0.008, 0]}
TILTS = {"Tilt10": 10.0, "Tilt20": 20.0, "Tilt10Minus": -10.0, "Tilt20Minus": -20.0}
SCENARIO_NAMES = ["Default", *SHIFTS, *TILTS, "TwoStage", "Rigid", "Soft", "Assembly"]

# What the paper's generalization settings ask of each named scenario: fixture and peg.
EXPECTED_FIXTURE = {
    "Default": ("hole", "cylinder"), **{name: ("hole", "cylinder") for name in SHIFTS},
    **{name: ("hole", "cylinder") for name in TILTS},
    "TwoStage": ("two_stage", "cylinder"), "Rigid": ("packing_rigid", "cylinder"),
    "Soft": ("packing_soft", "cylinder"), "Assembly": ("threaded_hole", "threaded"),
}


def load(scenario_file, name, text="{}"):
    return LoadScenario(filename=scenario_file, scenario_name=name, scenario_text=text)


# --- Loading ------------------------------------------------------------------


@pytest.mark.parametrize("name", SCENARIO_NAMES)
def test_every_named_scenario_loads(scenario_file, name):
    scenario = load(scenario_file, name)
    assert isinstance(scenario, Scenario)
    fixture, peg = EXPECTED_FIXTURE[name]
    assert scenario.fixture.name == fixture
    assert scenario.peg == peg
    assert 0 < scenario.fixture.success_depth <= FIXTURES[fixture].hole_depth
    # Touch is simulated by hydroelastic contact in every scenario.
    assert scenario.plant_config.contact_model.startswith("hydroelastic")
    assert scenario.plant_config.time_step > 0


def test_yaml_file_names_exactly_the_paper_scenarios(scenario_file):
    from pydrake.common.yaml import yaml_load
    assert sorted(yaml_load(filename=str(scenario_file))) == sorted(SCENARIO_NAMES)


@pytest.mark.parametrize("name", SHIFTS)
def test_the_shifts_move_the_hole_8mm_in_the_papers_four_directions(scenario_file, name):
    X_default = FixturePose(load(scenario_file, "Default").fixture)
    X_shift = FixturePose(load(scenario_file, name).fixture)
    np.testing.assert_allclose(X_shift.translation() - X_default.translation(), SHIFTS[name],
                               atol=1e-12)
    np.testing.assert_array_equal(X_shift.rotation().matrix(), X_default.rotation().matrix())


@pytest.mark.parametrize("name, degrees", [("Default", 0.0), *TILTS.items()])
def test_tilted_holes_axis_angle(scenario_file, name, degrees):
    z_F = FixturePose(load(scenario_file, name).fixture).rotation().matrix()[:, 2]
    assert np.degrees(np.arccos(np.clip(z_F[2], -1, 1))) == pytest.approx(abs(degrees), abs=1e-9)
    # Tilted about world y: the hole axis leans in the x-z plane, toward +x for a positive
    # angle and toward -x for a negative one (the paper tilts in +/-x).
    assert z_F[1] == pytest.approx(0.0, abs=1e-12)
    assert np.sign(z_F[0]) == np.sign(degrees)


def test_scenario_text_overrides_apply_on_top_of_the_file(scenario_file):
    text = ("robot: {gripper_force: 12.5}\n"
            "fixture: {translation: [0.5, 0.01, 0.03]}\n"
            "plant_config: {time_step: 0.002}\n"
            "controller: {max_actions: 7}")
    scenario = load(scenario_file, "Assembly", text)
    assert scenario.robot.gripper_force == 12.5
    assert scenario.fixture.translation == [0.5, 0.01, 0.03]
    assert scenario.plant_config.time_step == 0.002
    assert scenario.controller.max_actions == 7
    # Fields the override does not name keep the file's values, not the code defaults.
    assert scenario.fixture.name == "threaded_hole"
    assert scenario.fixture.success_depth == pytest.approx(0.018)
    assert scenario.script.insert_depth == pytest.approx(0.022)
    # And without the override, the file's values.
    plain = load(scenario_file, "Assembly")
    assert plain.robot.gripper_force != 12.5
    assert plain.fixture.translation == [0.55, 0.0, 0.03]


def test_scenario_yaml_leaves_out_a_later_field_at_its_default(scenario_file):
    """Runs journaled before script.hole_rpy_deg existed recorded their scenario without it: the
    identity text leaves it out while it is upright, and keeps it once the script is told a tilt."""
    from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

    from mimictouch_drake.scenario import ScenarioYaml

    scenario = load(scenario_file, "Tilt20")
    text = ScenarioYaml(scenario)
    assert "hole_rpy_deg" not in text
    assert [x for x in yaml_dump_typed(scenario).splitlines() if "hole_rpy_deg" not in x] \
        == text.splitlines()  # nothing else left out
    assert yaml_load_typed(schema=Scenario, data=text).script == scenario.script
    scenario.script.hole_rpy_deg = [0.0, 20.0, 0.0]
    told = ScenarioYaml(scenario)
    assert told == yaml_dump_typed(scenario)
    assert yaml_load_typed(schema=Scenario, data=told).script.hole_rpy_deg == [0.0, 20.0, 0.0]


def test_scenario_text_alone_overrides_defaults():
    scenario = LoadScenario(scenario_text="start: {seed: 5, translation_range: [0, 0, 0]}")
    assert scenario.start.seed == 5
    assert scenario.start.translation_range == [0, 0, 0]
    assert scenario.start.rpy_range_deg == Scenario().start.rpy_range_deg


# --- Errors name the field -----------------------------------------------------


@pytest.mark.parametrize("text, field", [
    ("robot: {gripper_forse: 3}", "robot.gripper_forse"),
    ("robot: {gripper_force: abc}", "robot.gripper_force"),
    ("fixture: {name: nope}", "fixture.name"),
    ("robot: {gripper_force: -1.0}", "robot.gripper_force"),
    ("start: {seed: 1.5}", "start.seed"),
    ("robot: {kp: [1, 2]}", "robot.kp"),
    ("fixture: {translation: [0.5, .nan, 0.1]}", "fixture.translation"),
    ("plant_config: {time_step: 0.0}", "plant_config.time_step"),
    ("plant_config: {contact_model: point}", "plant_config.contact_model"),
    ("plant_config: {time_stepp: 0.001}", "plant_config.time_stepp"),
    ("controller: {workspace_lower: [0.9, -0.35, 0.03]}", "controller.workspace_lower"),
    ("fixture: {success_depth: 0.5}", "fixture.success_depth"),
])
def test_bad_input_names_the_field(text, field):
    with pytest.raises(ScenarioError) as info:
        LoadScenario(scenario_text=text)
    assert field in str(info.value)


def test_bad_field_in_file_names_file_scenario_and_field(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("Good: {}\nBad:\n  robot: {gripper_forse: 3}\n")
    assert LoadScenario(filename=path, scenario_name="Good").robot == Scenario().robot
    with pytest.raises(ScenarioError) as info:
        LoadScenario(filename=path, scenario_name="Bad")
    message = str(info.value)
    assert "robot.gripper_forse" in message
    assert "bad.yaml" in message and "Bad" in message


def test_bad_value_in_file_is_blamed_on_the_file_not_the_text(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("Bad:\n  start: {seed: -2}\n")
    with pytest.raises(ScenarioError) as info:
        LoadScenario(filename=path, scenario_name="Bad",
                     scenario_text="{robot: {kp: [1, 1, 1, 1, 1, 1, 1]}}")
    message = str(info.value)
    assert message.startswith(f"{path} scenario 'Bad': start.seed") and "scenario_text" not in message


@pytest.mark.parametrize("source", ["text", "file"])
def test_malformed_yaml_is_one_line_naming_the_source_and_where(tmp_path, source):
    broken = "Bad:\n  start: {seed: [3\n"
    path = tmp_path / "broken.yaml"
    path.write_text(broken)
    with pytest.raises(ScenarioError) as info:
        if source == "text":
            LoadScenario(scenario_text="{start: {seed: 3")
        else:
            LoadScenario(filename=path, scenario_name="Bad")
    message = str(info.value)
    assert "\n" not in message and "malformed YAML at line" in message
    assert message.startswith("scenario_text: " if source == "text" else f"{path}: ")
    with pytest.raises(ScenarioError, match="no such scenario file"):
        LoadScenario(filename=tmp_path / "missing.yaml", scenario_name="Default")


def test_unknown_scenario_name_is_named(scenario_file):
    with pytest.raises(ScenarioError) as info:
        load(scenario_file, "NoSuchScenario")
    assert "NoSuchScenario" in str(info.value)


def test_scenario_error_is_a_value_error():
    assert issubclass(ScenarioError, ValueError)


# --- Seeded start pose -----------------------------------------------------------


def _wrap(angle):
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def _start(seed, extra=""):
    return LoadScenario(scenario_text=f"start: {{seed: {seed}{extra}}}")


def test_start_pose_same_seed_same_pose():
    a, b = StartPose(_start(3).start), StartPose(_start(3).start)
    assert a.IsExactlyEqualTo(b)


def test_start_pose_different_seeds_different_poses():
    poses = [StartPose(_start(seed).start) for seed in range(10)]
    for i in range(len(poses)):
        for j in range(i + 1, len(poses)):
            assert not poses[i].IsNearlyEqualTo(poses[j], 1e-6), (i, j)


def test_start_pose_within_configured_ranges():
    extra = (", translation: [0.45, 0.05, 0.25], rpy_deg: [180, 0, 90], "
             "translation_range: [0.03, 0.01, 0.005], rpy_range_deg: [4, 3, 10]")
    p_nominal = np.array([0.45, 0.05, 0.25])
    rpy_nominal = np.radians([180, 0, 90])
    dp_range = np.array([0.03, 0.01, 0.005])
    drpy_range = np.radians([4, 3, 10])
    dps, drpys = [], []
    for seed in range(60):
        X = StartPose(_start(seed, extra).start)
        dp = X.translation() - p_nominal
        drpy = _wrap(RollPitchYaw(X.rotation()).vector() - rpy_nominal)
        assert np.all(np.abs(dp) <= dp_range + 1e-12), seed
        assert np.all(np.abs(drpy) <= drpy_range + 1e-9), seed
        dps.append(dp)
        drpys.append(drpy)
    # The randomization covers its range (not, say, a tenth of it) on both sides, every axis.
    dps, drpys = np.array(dps), np.array(drpys)
    assert np.all(dps.max(axis=0) > 0.6 * dp_range) and np.all(dps.min(axis=0) < -0.6 * dp_range)
    assert np.all(drpys.max(axis=0) > 0.6 * drpy_range)
    assert np.all(drpys.min(axis=0) < -0.6 * drpy_range)


def test_start_pose_without_randomization_is_nominal():
    scenario = LoadScenario(scenario_text=(
        "start: {seed: 9, translation_range: [0, 0, 0], rpy_range_deg: [0, 0, 0]}"))
    X = StartPose(scenario.start)
    np.testing.assert_allclose(X.translation(), [0.50, 0.0, 0.22], atol=1e-12)
    # rpy (180, 0, 0): E's z axis points straight down.
    np.testing.assert_allclose(X.rotation().matrix()[:, 2], [0, 0, -1], atol=1e-12)


# --- Actions ------------------------------------------------------------------------


def _rpy_matrix(r, p, y):
    """R = Rz(y) Ry(p) Rx(r), written out independently of Drake."""
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def _random_pose(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    return RigidTransform(RotationMatrix(R), rng.uniform(-1, 1, 3))


def test_apply_and_between_are_inverses():
    rng = np.random.default_rng(7)
    for _ in range(50):
        X_from, X_to = _random_pose(rng), _random_pose(rng)
        a = DeltaPoseBetween(X_from, X_to)
        assert a.shape == (6,)
        assert ApplyDeltaPose(X_from, a).IsNearlyEqualTo(X_to, 1e-9)
        # And the other way round, for actions in the canonical roll-pitch-yaw range.
        b = np.concatenate([rng.uniform(-0.1, 0.1, 3), rng.uniform(-1.2, 1.2, 3)])
        np.testing.assert_allclose(DeltaPoseBetween(X_from, ApplyDeltaPose(X_from, b)), b,
                                   atol=1e-9)


def test_translation_is_in_world_axes():
    rng = np.random.default_rng(8)
    for _ in range(10):
        X = _random_pose(rng)
        dp = rng.uniform(-0.05, 0.05, 3)
        X_new = ApplyDeltaPose(X, np.concatenate([dp, np.zeros(3)]))
        np.testing.assert_allclose(X_new.translation(), X.translation() + dp, atol=1e-12)
        np.testing.assert_allclose(X_new.rotation().matrix(), X.rotation().matrix(), atol=1e-12)


def test_rotation_is_about_the_origin_in_world_axes():
    rng = np.random.default_rng(9)
    for _ in range(10):
        X = _random_pose(rng)
        drpy = rng.uniform(-0.5, 0.5, 3)
        X_new = ApplyDeltaPose(X, np.concatenate([np.zeros(3), drpy]))
        np.testing.assert_allclose(X_new.translation(), X.translation(), atol=1e-12)
        np.testing.assert_allclose(X_new.rotation().matrix(),
                                   _rpy_matrix(*drpy) @ X.rotation().matrix(), atol=1e-12)


def test_yaw_action_turns_a_downward_gripper_about_world_z():
    # E pointing down (rpy 180, 0, 0); a +90 degree yaw turns its x axis from world +x to +y.
    X = RigidTransform(RotationMatrix(_rpy_matrix(np.pi, 0, 0)), [0.5, 0, 0.2])
    X_new = ApplyDeltaPose(X, [0, 0, 0, 0, 0, np.pi / 2])
    np.testing.assert_allclose(X_new.rotation().matrix()[:, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(X_new.rotation().matrix()[:, 2], [0, 0, -1], atol=1e-12)


@pytest.mark.parametrize("action", [
    [0.0] * 5, [0.0] * 7, [[0.0] * 6], [0, 0, np.nan, 0, 0, 0], [0, 0, 0, np.inf, 0, 0], []])
def test_bad_actions_raise(action):
    with pytest.raises(ValueError):
        ApplyDeltaPose(RigidTransform(), action)
