"""Typed scenario configuration, loaded from YAML with `pydrake.common.yaml.yaml_load_typed`.

A scenario names everything needed to build and run one insertion diagram: the fixture and its pose,
the peg, the robot's start configuration and its randomization, the gripper force, the contact and
simulator settings, and the controller's rates and limits. Every field has a default that works;
`diagrams/insertion.yaml` names the paper's settings (`Default`, `Shift`, `Tilt10`, ...).

Each section is a typed dataclass with commented fields and working defaults. Sections that
belong to one part live beside it: `world.FixtureConfig` and `world.StartConfig`,
`panda.RobotConfig`, `sensors.tactile.TactileSensorConfig`,
`sensors.microphone.ContactMicrophoneConfig`, `hardware.config.HardwareConfig`. Here are the
controller's and the scripted insertion's sections, the Scenario that holds them all, and
`LoadScenario`, whose errors name the file, the scenario and the field.
"""


import copy
import dataclasses
import typing
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from pydrake.common.yaml import yaml_dump_typed, yaml_load, yaml_load_typed
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import SimulatorConfig

from mimictouch_drake.hardware.config import HardwareConfig
from mimictouch_drake.panda import RobotConfig
from mimictouch_drake.sensors.microphone.config import ContactMicrophoneConfig
from mimictouch_drake.sensors.tactile.sensor import TactileSensorConfig
from mimictouch_drake.validation import ScenarioError, require, require_vector
from mimictouch_drake.world import FIXTURES, FixtureConfig, StartConfig

__all__ = ["ControllerConfig", "LoadScenario", "Scenario", "ScenarioError", "ScenarioYaml",
           "ScriptConfig"]


@dataclass
class ControllerConfig:
    # Rate of policy actions, Hz (the paper: 15 Hz).
    policy_rate: float = 15.0
    # Episode length in actions; success must happen within it (the paper: 100).
    max_actions: int = 100
    # Workspace box for the desired end-effector position, world frame, m.
    workspace_lower: list[float] = field(default_factory=lambda: [0.25, -0.35, 0.03])
    workspace_upper: list[float] = field(default_factory=lambda: [0.80, 0.35, 0.50])
    # How far the desired end-effector pose may lead the measured one, m and degrees; this bounds
    # the force the arm presses with when it is blocked (about 3 N at the default joint impedance).
    max_lead: float = 0.008
    max_lead_angle_deg: float = 8.0
    # End-effector speed limits of differential IK, m/s and rad/s.
    max_translational_speed: float = 0.15
    max_angular_speed: float = 0.8

    def validate(self, name: str = "controller") -> None:
        require(self.policy_rate > 0, f"{name}.policy_rate", f"must be > 0 Hz, got {self.policy_rate}")
        require(self.max_actions > 0, f"{name}.max_actions", f"must be > 0, got {self.max_actions}")
        require_vector(self.workspace_lower, 3, f"{name}.workspace_lower")
        require_vector(self.workspace_upper, 3, f"{name}.workspace_upper")
        require(all(lo < hi for lo, hi in zip(self.workspace_lower, self.workspace_upper)),
                 f"{name}.workspace_lower", "must be below workspace_upper on every axis")
        require(self.max_lead > 0, f"{name}.max_lead", f"must be > 0 m, got {self.max_lead}")
        require(self.max_lead_angle_deg > 0, f"{name}.max_lead_angle_deg",
                 f"must be > 0 degrees, got {self.max_lead_angle_deg}")
        require(self.max_translational_speed > 0, f"{name}.max_translational_speed", "must be > 0")
        require(self.max_angular_speed > 0, f"{name}.max_angular_speed", "must be > 0")


@dataclass
class ScriptConfig:
    # Where the script believes the hole is (it is not told about shifts or tilts), world, m.
    hole_translation: list[float] = field(default_factory=lambda: [0.55, 0.0, 0.05])
    # How it believes the hole is oriented, roll-pitch-yaw in degrees (upright unless told, as
    # `eval.generalization.TruePoseScript` tells it the fixture's true pose); it approaches and
    # inserts along the believed hole axis.
    hole_rpy_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    # Height of the peg's bottom above the rim at the end of the approach, m.
    approach_clearance: float = 0.015
    # Largest translation per action while approaching and while inserting, m.
    approach_step: float = 0.008
    insert_step: float = 0.004
    # Largest rotation per action, degrees.
    rotation_step_deg: float = 3.0
    # How far below the rim the script drives the peg's bottom, m.
    insert_depth: float = 0.036

    def validate(self, name: str = "script") -> None:
        require_vector(self.hole_translation, 3, f"{name}.hole_translation")
        require_vector(self.hole_rpy_deg, 3, f"{name}.hole_rpy_deg")
        for key in ("approach_clearance", "approach_step", "insert_step", "rotation_step_deg",
                    "insert_depth"):
            require(getattr(self, key) > 0, f"{name}.{key}", f"must be > 0, got {getattr(self, key)}")


def _default_plant_config() -> MultibodyPlantConfig:
    # "lagged" (SAP's solver with lagged friction) slides smoothly, where "sap" makes sliding
    # contacts glide off (Drake's DiscreteContactApproximation notes): the sensors need slip.
    # Unsampled output ports keep the contact results in step with the body poses, so that a
    # tactile frame draws the contact where the pad is now (and the first frame shows the grasp).
    return MultibodyPlantConfig(
        time_step=2.5e-3,
        contact_model="hydroelastic_with_fallback",
        discrete_contact_approximation="lagged",
        contact_surface_representation="polygon",
        use_sampled_output_ports=False,
    )


def _default_simulator_config() -> SimulatorConfig:
    return SimulatorConfig(target_realtime_rate=0.0, publish_every_time_step=False)


@dataclass
class Scenario:
    # The task fixture (hole) and its pose.
    fixture: FixtureConfig = field(default_factory=FixtureConfig)
    # The robot: model, nominal configuration, driver gains, gripper force.
    robot: RobotConfig = field(default_factory=RobotConfig)
    # Start pose of the end-effector and its seeded randomization.
    start: StartConfig = field(default_factory=StartConfig)
    # Policy rate, episode length, workspace and speed limits.
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    # The scripted insertion's beliefs and steps.
    script: ScriptConfig = field(default_factory=ScriptConfig)
    # The GelSight-like tactile sensor on the left finger's pad.
    tactile: TactileSensorConfig = field(default_factory=TactileSensorConfig)
    # The piezo contact microphone at the base of the hole.
    microphone: ContactMicrophoneConfig = field(default_factory=ContactMicrophoneConfig)
    # The hardware station and the sim-as-hardware bench: LCM, devices, safety limits.
    hardware: HardwareConfig = field(default_factory=HardwareConfig)
    # Drake's plant settings: time step, hydroelastic contact, solver.
    plant_config: MultibodyPlantConfig = field(default_factory=_default_plant_config)
    # Drake's simulator settings.
    simulator_config: SimulatorConfig = field(default_factory=_default_simulator_config)

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        self.fixture.validate()
        self.robot.validate()
        self.start.validate()
        self.controller.validate()
        self.script.validate()
        self.tactile.validate()
        self.microphone.validate()
        self.hardware.validate()
        pc = self.plant_config
        require(pc.time_step > 0, "plant_config.time_step",
                 f"must be > 0 (a discrete plant), got {pc.time_step}")
        require(pc.contact_model in ("hydroelastic", "hydroelastic_with_fallback"),
                 "plant_config.contact_model",
                 f"touch is simulated by hydroelastic contact; got '{pc.contact_model}'")
        require(pc.discrete_contact_approximation in ("sap", "similar", "lagged"),
                 "plant_config.discrete_contact_approximation",
                 "the arm driver uses the plant's implicit PD control, which needs a SAP-family "
                 f"solver (sap, similar, lagged); got '{pc.discrete_contact_approximation}'")
        require(self.robot.command_period >= pc.time_step, "robot.command_period",
                 "must be at least plant_config.time_step")

    @property
    def peg(self) -> str:
        return FIXTURES[self.fixture.name].peg


def _fields_of(schema) -> dict[str, object]:
    """Field name -> type for a dataclass or a Drake config (pybind `__fields__`)."""
    if dataclasses.is_dataclass(schema):
        hints = typing.get_type_hints(schema)
        return {f.name: hints[f.name] for f in dataclasses.fields(schema)}
    return {f.name: f.type for f in getattr(schema, "__fields__", ())}


def _check_data(schema, data, path: str) -> None:
    """Walks raw YAML data against the schema so errors name the offending field."""
    fields = _fields_of(schema)
    if not fields:
        return
    if not isinstance(data, dict):
        raise ScenarioError(f"{path or 'scenario'}: expected a mapping, got {data!r}")
    for key, value in data.items():
        name = f"{path}.{key}" if path else key
        if key not in fields:
            raise ScenarioError(f"{name}: unknown field; expected one of {sorted(fields)}")
        _check_value(fields[key], value, name)


def _check_value(kind, value, name: str) -> None:
    origin = typing.get_origin(kind)
    if origin is list:
        if not isinstance(value, list):
            raise ScenarioError(f"{name}: expected a list, got {value!r}")
        (item,) = typing.get_args(kind)
        for i, x in enumerate(value):
            _check_value(item, x, f"{name}[{i}]")
    elif kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"{name}: expected a number, got {value!r}")
    elif kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{name}: expected an integer, got {value!r}")
    elif kind is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"{name}: expected true or false, got {value!r}")
    elif kind is str:
        if not isinstance(value, str):
            raise ScenarioError(f"{name}: expected a string, got {value!r}")
    else:
        _check_data(kind, value, name)


def _ParseYaml(**source) -> object:
    """yaml_load(filename=...) or yaml_load(data=...), a malformed text reported in one line with
    where it stopped being YAML."""
    try:
        return yaml_load(**source)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise ScenarioError(f"malformed YAML{at}: {problem}") from None


def LoadScenario(*, filename: str | Path | None = None, scenario_name: str | None = None,
                 scenario_text: str = "{}") -> Scenario:
    """Loads `scenario_name` from `filename`, then applies `scenario_text` (YAML) on top.

    Errors name the file, the scenario and the field (or, for text that is not YAML, where it
    stops being YAML): a bad value in the file is blamed on the file's scenario, one in
    `scenario_text` on scenario_text.
    """
    scenario = Scenario()
    where = "scenario_text"
    try:
        if filename is not None:
            where = f"{filename}"
            if not Path(filename).is_file():
                raise ScenarioError("no such scenario file")
            raw = _ParseYaml(filename=str(filename))
            if not isinstance(raw, dict):
                raise ScenarioError(f"expected a mapping of scenario names, got {raw!r}")
            if scenario_name is None:
                raise ScenarioError(f"--scenario_name is required; the file names {sorted(raw)}")
            if scenario_name not in raw:
                raise ScenarioError(
                    f"no scenario '{scenario_name}'; the file names {sorted(raw)}")
            where = f"{filename} scenario '{scenario_name}'"
            _check_data(Scenario, raw[scenario_name], "")
            scenario = yaml_load_typed(schema=Scenario, filename=str(filename),
                                       child_name=scenario_name, defaults=scenario)
            scenario.validate()
        where = "scenario_text"
        _check_data(Scenario, _ParseYaml(data=scenario_text) or {}, "")
        scenario = yaml_load_typed(schema=Scenario, data=scenario_text, defaults=scenario)
        scenario.validate()
    except ScenarioError as e:
        raise ScenarioError(f"{where}: {e}") from None
    except (RuntimeError, ValueError) as e:
        raise ScenarioError(f"{where}: {e}") from None
    return scenario


# Fields added after runs were journaled (rollout CSVs' .run.json, residual SAC checkpoints), as
# (section, field, default): left out of `ScenarioYaml` while at their defaults, so that those
# runs still resume.
_FIELDS_ADDED_LATER = (("script", "hole_rpy_deg", [0.0, 0.0, 0.0]),)


def ScenarioYaml(scenario: Scenario) -> str:
    """The scenario as YAML (`yaml_dump_typed`), as runs record it to know their scenario again:
    fields added later are left out while at their defaults (loading the text gives them back)."""
    text = yaml_dump_typed(scenario)
    for section, name, default in _FIELDS_ADDED_LATER:
        if getattr(getattr(scenario, section), name) != default:
            continue
        # the field's one line ("  name: value") inside its top-level section
        begin = text.index(f"\n  {name}:", text.index(f"\n{section}:\n"))
        text = text[:begin] + text[text.index("\n", begin + 1):]
    return text


def RolloutScenario(scenario: Scenario, seed: int) -> Scenario:
    """The scenario of one rollout (or residual episode): its start pose randomized with `seed`."""
    s = copy.deepcopy(scenario)
    s.start.seed = int(seed)
    s.validate()
    return s
