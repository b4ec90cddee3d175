"""Typed scenario configuration, loaded from YAML with `pydrake.common.yaml.yaml_load_typed`.

A scenario names everything needed to build and run one insertion diagram: the fixture and its pose,
the peg, the robot's start configuration and its randomization, the gripper force, the contact and
simulator settings, and the controller's rates and limits. Every field has a default that works;
`diagrams/insertion.yaml` names the paper's settings (`Default`, `Shift`, `Tilt10`, ...).
"""


import dataclasses
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path

from pydrake.common.yaml import yaml_load, yaml_load_typed
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import SimulatorConfig

from mimictouch_drake.systems.tactile_sensor import TactileSensorConfig


class ScenarioError(ValueError):
    """A scenario field is missing, unknown, of the wrong type or out of range."""


@dataclass(frozen=True)
class FixtureInfo:
    """What the rest of the code needs to know about one fixture model."""

    sdf: str  # path below models/
    hole_radius: float  # m, radius of the opening the peg must enter (pocket half-width)
    hole_depth: float  # m, from the rim to the bottom
    peg: str  # the peg this fixture is used with


# The hole frame of each model has its origin at the centre of the opening on the rim plane,
# +z out of the hole. Radii and depths are the paper's appendix figures.
FIXTURES: dict[str, FixtureInfo] = {
    "hole": FixtureInfo("fixtures/hole.sdf", 0.020, 0.040, "cylinder"),
    "two_stage": FixtureInfo("fixtures/two_stage.sdf", 0.020, 0.050, "cylinder"),
    "threaded_hole": FixtureInfo("fixtures/threaded_hole.sdf", 0.010, 0.025, "threaded"),
    "packing_rigid": FixtureInfo("fixtures/packing_rigid.sdf", 0.0225, 0.040, "cylinder"),
    "packing_soft": FixtureInfo("fixtures/packing_soft.sdf", 0.0225, 0.040, "cylinder"),
}

PEGS = ("cylinder", "threaded")
# The paper's Shift setting moves the hole 8 mm in each of four directions; these are the named
# scenarios of diagrams/insertion.yaml for them (`Shift` is the +x case).
SHIFT_SCENARIOS = {"+x": "Shift", "-x": "ShiftMinusX", "+y": "ShiftPlusY", "-y": "ShiftMinusY"}


def _require(condition: bool, name: str, message: str) -> None:
    if not condition:
        raise ScenarioError(f"{name}: {message}")


def _require_vector(value, size: int, name: str) -> None:
    _require(len(value) == size, name, f"expected {size} numbers, got {len(value)}")
    _require(all(math.isfinite(x) for x in value), name, "every entry must be finite")


@dataclass
class FixtureConfig:
    # Fixture model: one of FIXTURES (hole, two_stage, threaded_hole, packing_rigid, packing_soft).
    name: str = "hole"
    # Position of the hole frame (centre of the opening on the rim) in world, m.
    translation: list[float] = field(default_factory=lambda: [0.55, 0.0, 0.05])
    # Orientation of the hole frame in world, roll-pitch-yaw in degrees (tilted holes).
    rpy_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    # Success: the peg's bottom at least this far below the rim, m (the paper: 30 mm).
    success_depth: float = 0.030

    def validate(self, name: str = "fixture") -> None:
        _require(self.name in FIXTURES, f"{name}.name",
                 f"unknown fixture '{self.name}'; expected one of {sorted(FIXTURES)}")
        _require_vector(self.translation, 3, f"{name}.translation")
        _require_vector(self.rpy_deg, 3, f"{name}.rpy_deg")
        depth = FIXTURES[self.name].hole_depth
        _require(0 < self.success_depth <= depth, f"{name}.success_depth",
                 f"must be in (0, {depth}] m for fixture '{self.name}', got {self.success_depth}")


@dataclass
class StartConfig:
    # Nominal start pose of the end-effector frame E (between the pads), in world, m.
    translation: list[float] = field(default_factory=lambda: [0.50, 0.0, 0.22])
    # Nominal start orientation of E, roll-pitch-yaw in degrees (180, 0, 0: pointing down).
    rpy_deg: list[float] = field(default_factory=lambda: [180.0, 0.0, 0.0])
    # Uniform randomization of the start translation, +/- m per world axis.
    translation_range: list[float] = field(default_factory=lambda: [0.02, 0.02, 0.01])
    # Uniform randomization of the start orientation, +/- degrees per roll-pitch-yaw angle.
    rpy_range_deg: list[float] = field(default_factory=lambda: [2.0, 2.0, 5.0])
    # Seed of the start-pose randomization; the same seed gives the same start.
    seed: int = 0

    def validate(self, name: str = "start") -> None:
        _require_vector(self.translation, 3, f"{name}.translation")
        _require_vector(self.rpy_deg, 3, f"{name}.rpy_deg")
        _require_vector(self.translation_range, 3, f"{name}.translation_range")
        _require_vector(self.rpy_range_deg, 3, f"{name}.rpy_range_deg")
        _require(all(x >= 0 for x in self.translation_range + self.rpy_range_deg),
                 f"{name}.translation_range/rpy_range_deg", "ranges must be >= 0")
        _require(self.seed >= 0, f"{name}.seed", f"must be >= 0, got {self.seed}")


@dataclass
class RobotConfig:
    # Panda model: "bundled" (models/panda, offline) or "drake_models" (needs a network).
    model: str = "bundled"
    # Joint configuration the start-pose IK starts from and is pulled towards, rad.
    nominal_q: list[float] = field(
        default_factory=lambda: [0.0, 0.1, 0.0, -2.3, 0.0, 2.4, 0.785])
    # Joint stiffness of the position driver, N m/rad: a compliant joint impedance (the Panda takes
    # user stiffnesses), about 300-440 N/m at the peg's bottom near the hole, like the simulated
    # human hand's 400 N/m. Demonstrated actions then press about as hard on the robot as they did
    # in the hand; with libfranka's default [3000, 3000, 3000, 2500, 2500, 2000, 2000] (about
    # 6,000 N/m) a few millimetres of lead press tens of newtons, and on Shift the rim's friction
    # held the peg's bottom while the arm slid on and turned the peg in the grasp (kNN 0/8).
    kp: list[float] = field(
        default_factory=lambda: [200.0, 200.0, 200.0, 200.0, 60.0, 40.0, 15.0])
    # Joint damping of the position driver, N m s/rad.
    kd: list[float] = field(
        default_factory=lambda: [20.0, 20.0, 20.0, 20.0, 5.0, 3.0, 1.0])
    # Grasp force the gripper squeezes the peg with, N (Franka hand: up to 70 N continuous). Near the
    # human's precision grip (10 N), so that the grasp prints on the gel much as the human's grip
    # did (at 40 N the print alone set robot frames 2.5 apart from the human's in embedding space,
    # the human's own frames 0.03, and kNN on Shift scored 0/8), yet firm enough that contact on
    # the rim does not turn the peg in the grasp (at 10 N it did in 6 of 8 Shift rollouts).
    gripper_force: float = 20.0
    # Period of joint position commands (differential IK and driver interpolation), s.
    command_period: float = 0.005

    def validate(self, name: str = "robot") -> None:
        _require(self.model in ("bundled", "drake_models"), f"{name}.model",
                 f"expected 'bundled' or 'drake_models', got '{self.model}'")
        _require_vector(self.nominal_q, 7, f"{name}.nominal_q")
        _require_vector(self.kp, 7, f"{name}.kp")
        _require_vector(self.kd, 7, f"{name}.kd")
        _require(all(x >= 0 for x in self.kp + self.kd), f"{name}.kp/kd", "gains must be >= 0")
        _require(math.isfinite(self.gripper_force) and 0 <= self.gripper_force <= 140,
                 f"{name}.gripper_force",
                 f"must be in [0, 140] N (the Franka hand's maximum), got {self.gripper_force}")
        _require(self.command_period > 0, f"{name}.command_period",
                 f"must be > 0 s, got {self.command_period}")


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
        _require(self.policy_rate > 0, f"{name}.policy_rate", f"must be > 0 Hz, got {self.policy_rate}")
        _require(self.max_actions > 0, f"{name}.max_actions", f"must be > 0, got {self.max_actions}")
        _require_vector(self.workspace_lower, 3, f"{name}.workspace_lower")
        _require_vector(self.workspace_upper, 3, f"{name}.workspace_upper")
        _require(all(lo < hi for lo, hi in zip(self.workspace_lower, self.workspace_upper)),
                 f"{name}.workspace_lower", "must be below workspace_upper on every axis")
        _require(self.max_lead > 0, f"{name}.max_lead", f"must be > 0 m, got {self.max_lead}")
        _require(self.max_lead_angle_deg > 0, f"{name}.max_lead_angle_deg",
                 f"must be > 0 degrees, got {self.max_lead_angle_deg}")
        _require(self.max_translational_speed > 0, f"{name}.max_translational_speed", "must be > 0")
        _require(self.max_angular_speed > 0, f"{name}.max_angular_speed", "must be > 0")


@dataclass
class ScriptConfig:
    # Where the script believes the hole is (it is not told about shifts or tilts), world, m.
    hole_translation: list[float] = field(default_factory=lambda: [0.55, 0.0, 0.05])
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
        _require_vector(self.hole_translation, 3, f"{name}.hole_translation")
        for key in ("approach_clearance", "approach_step", "insert_step", "rotation_step_deg",
                    "insert_depth"):
            _require(getattr(self, key) > 0, f"{name}.{key}", f"must be > 0, got {getattr(self, key)}")


@dataclass
class MicrophoneConfig:
    # Audio sample rate, Hz (the paper's contact microphone: 44.1 kHz).
    sample_rate: float = 44100.0
    # Length of the audio window the policy sees, s (the paper: 0.5 s).
    window_duration: float = 0.5
    # Rate of new windows, Hz (the policy rate: each brings 1/15 s of new audio).
    update_rate: float = 15.0
    # How often the fixture's contacts are sampled for synthesis, s.
    contact_sample_period: float = 0.01
    # RMS of the noise floor, full scale.
    noise_floor: float = 1e-4
    # Seed of the microphone's noise.
    seed: int = 0

    def validate(self, name: str = "microphone") -> None:
        for key in ("sample_rate", "window_duration", "update_rate", "contact_sample_period"):
            _require(getattr(self, key) > 0, f"{name}.{key}", f"must be > 0, got {getattr(self, key)}")
        _require(self.noise_floor >= 0, f"{name}.noise_floor", f"must be >= 0, got {self.noise_floor}")
        _require(self.seed >= 0, f"{name}.seed", f"must be >= 0, got {self.seed}")
        chunk = self.sample_rate / self.update_rate
        _require(self.window_duration * self.sample_rate >= chunk - 1e-9, f"{name}.window_duration",
                 f"the window ({self.window_duration} s) must hold at least one update "
                 f"({1 / self.update_rate:.4f} s)")


# Franka's published joint limits (rad, rad/s): the hardware path's last line of defence.
FRANKA_POSITION_LOWER = [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]
FRANKA_POSITION_UPPER = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]
FRANKA_VELOCITY_LIMIT = [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61]
CLOCKS = ("wall", "simulation")


@dataclass
class PandaLcmConfig:
    # Channels of Drake's Franka driver (drake-franka-driver, --control_mode=position): it
    # listens for lcmt_panda_command and publishes lcmt_panda_status (at 1 kHz).
    command_channel: str = "PANDA_COMMAND"
    status_channel: str = "PANDA_STATUS"
    # Channels of Drake's Franka hand driver (franka_hand_driver): lcmt_schunk_wsg_command in
    # (target_position_mm = finger width in mm, force = grasp force in N),
    # lcmt_schunk_wsg_status out (actual_position_mm = width in mm).
    hand_command_channel: str = "PANDA_HAND_COMMAND"
    hand_status_channel: str = "PANDA_HAND_STATUS"
    # What stamps command utimes and ages status messages: "wall" (microseconds since the epoch,
    # which the driver compares with its own clock) or "simulation" (the diagram's time: the
    # in-process bench). Both ends of the link must use the same clock.
    clock: str = "wall"
    # The driver ignores commands older than this (its --expire_sec, default 0.1 s) and holds
    # the last one; the sim driver does the same, s.
    expire_sec: float = 0.1
    # Watchdog: with no status newer than this, stop following the controller and hold the last
    # measured position (latched until the diagram is re-initialized), s.
    status_timeout: float = 0.02
    # Initialization waits this long (wall clock) for the first status from the driver, s;
    # 0 only takes what has already arrived.
    status_wait_timeout: float = 5.0
    # Joint position limits enforced before a command is sent, rad (Franka's published limits).
    position_lower: list[float] = field(default_factory=lambda: list(FRANKA_POSITION_LOWER))
    position_upper: list[float] = field(default_factory=lambda: list(FRANKA_POSITION_UPPER))
    # Joint speed limits between consecutive commands, rad/s (Franka's published limits).
    velocity_limit: list[float] = field(default_factory=lambda: list(FRANKA_VELOCITY_LIMIT))
    # Box the end-effector E of every command must lie in, world frame, m (the controller's box,
    # 2 cm larger on every side).
    workspace_lower: list[float] = field(default_factory=lambda: [0.23, -0.37, 0.01])
    workspace_upper: list[float] = field(default_factory=lambda: [0.82, 0.37, 0.52])
    # Gripper commands: the widest opening (m) and the largest grasp force (N) that may be sent
    # (the Franka hand: 0.08 m, 70 N continuous).
    hand_max_width: float = 0.08
    hand_max_force: float = 70.0
    # Period of gripper commands (the hand driver runs at 10 Hz and ignores repeats), s.
    hand_command_period: float = 0.1

    def validate(self, name: str = "hardware.panda") -> None:
        for key in ("command_channel", "status_channel", "hand_command_channel",
                    "hand_status_channel"):
            _require(bool(getattr(self, key)), f"{name}.{key}", "must not be empty")
        _require(self.clock in CLOCKS, f"{name}.clock",
                 f"expected one of {list(CLOCKS)}, got '{self.clock}'")
        for key in ("expire_sec", "status_timeout", "hand_command_period", "hand_max_width"):
            value = getattr(self, key)
            _require(math.isfinite(value) and value > 0, f"{name}.{key}", f"must be > 0, got {value}")
        _require(self.status_wait_timeout >= 0, f"{name}.status_wait_timeout",
                 f"must be >= 0 s, got {self.status_wait_timeout}")
        _require(math.isfinite(self.hand_max_force) and 0 < self.hand_max_force <= 140,
                 f"{name}.hand_max_force", f"must be in (0, 140] N, got {self.hand_max_force}")
        for key in ("position_lower", "position_upper", "velocity_limit"):
            _require_vector(getattr(self, key), 7, f"{name}.{key}")
        _require(all(lo < hi for lo, hi in zip(self.position_lower, self.position_upper)),
                 f"{name}.position_lower", "must be below position_upper for every joint")
        _require(all(v > 0 for v in self.velocity_limit), f"{name}.velocity_limit",
                 "every limit must be > 0 rad/s")
        _require_vector(self.workspace_lower, 3, f"{name}.workspace_lower")
        _require_vector(self.workspace_upper, 3, f"{name}.workspace_upper")
        _require(all(lo < hi for lo, hi in zip(self.workspace_lower, self.workspace_upper)),
                 f"{name}.workspace_lower", "must be below workspace_upper on every axis")


@dataclass
class GelSightCameraConfig:
    # Where frames come from: "device" (a camera, cv2.VideoCapture), "video" (a video file) or
    # "images" (a folder of PNG/JPEG frames, in name order); the last two replay recordings.
    source: str = "device"
    # The camera's index ("0") or device path ("/dev/video2"), or the video file or image folder.
    device: str = "0"
    # Region of the raw frame to keep, [x, y, width, height] in pixels; all zeros keeps the
    # whole frame. The kept region is resized to tactile.width x tactile.height.
    crop: list[int] = field(default_factory=lambda: [0, 0, 0, 0])
    # Frames averaged at start into the background image (the unpressed gel).
    background_frames: int = 5
    # How long to wait for a frame from a live camera, s.
    frame_timeout: float = 2.0

    def validate(self, name: str = "hardware.gelsight") -> None:
        _require(self.source in ("device", "video", "images"), f"{name}.source",
                 f"expected 'device', 'video' or 'images', got '{self.source}'")
        _require(bool(self.device), f"{name}.device", "must name a camera, a video or a folder")
        _require(len(self.crop) == 4 and all(x >= 0 for x in self.crop), f"{name}.crop",
                 f"expected [x, y, width, height] with entries >= 0, got {self.crop}")
        _require((self.crop[2] > 0) == (self.crop[3] > 0), f"{name}.crop",
                 "width and height must both be > 0 (or all four entries 0: no crop)")
        _require(self.background_frames >= 1, f"{name}.background_frames",
                 f"must be >= 1, got {self.background_frames}")
        _require(self.frame_timeout > 0, f"{name}.frame_timeout",
                 f"must be > 0 s, got {self.frame_timeout}")


@dataclass
class MicrophoneSourceConfig:
    # Where audio comes from: "device" (an input device through `sounddevice`, the optional
    # `audio` extra) or "wav" (a WAV file, replayed at its own rate).
    source: str = "device"
    # The input device: a sounddevice index ("3") or a name fragment ("USB Audio"); "" is the
    # system's default input. For "wav", the file.
    device: str = ""
    # Rate the device is opened at, Hz; the stream is resampled to microphone.sample_rate.
    device_sample_rate: float = 44100.0
    # The input channel the contact microphone is on (0 = the first).
    channel: int = 0

    def validate(self, name: str = "hardware.microphone") -> None:
        _require(self.source in ("device", "wav"), f"{name}.source",
                 f"expected 'device' or 'wav', got '{self.source}'")
        _require(self.source != "wav" or bool(self.device), f"{name}.device",
                 "must name the WAV file when source is 'wav'")
        _require(math.isfinite(self.device_sample_rate) and self.device_sample_rate > 0,
                 f"{name}.device_sample_rate", f"must be > 0 Hz, got {self.device_sample_rate}")
        _require(self.channel >= 0, f"{name}.channel", f"must be >= 0, got {self.channel}")


@dataclass
class SimDriverConfig:
    # Period of the sim driver's status messages, s (the real driver: 1 ms).
    status_period: float = 0.005
    # Period of the sim hand driver's status messages, s.
    hand_status_period: float = 0.05

    def validate(self, name: str = "hardware.sim_driver") -> None:
        for key in ("status_period", "hand_status_period"):
            value = getattr(self, key)
            _require(math.isfinite(value) and value > 0, f"{name}.{key}", f"must be > 0 s, got {value}")


@dataclass
class HardwareConfig:
    # Build the hardware station (the Panda over LCM, camera, microphone) instead of the
    # simulated one; MakeStation(..., hardware=True/False) overrides it.
    enabled: bool = False
    # LCM URL of the robot network; the default is Drake's (multicast, ttl=0: this host only).
    # Tests use "memq://" (in-process).
    lcm_url: str = "udpm://239.255.76.67:7667?ttl=0"
    # The Panda and its hand over LCM: channels, clock, watchdog and safety limits.
    panda: PandaLcmConfig = field(default_factory=PandaLcmConfig)
    # The GelSight Mini camera (or a replayed recording).
    gelsight: GelSightCameraConfig = field(default_factory=GelSightCameraConfig)
    # The contact microphone (or a replayed WAV).
    microphone: MicrophoneSourceConfig = field(default_factory=MicrophoneSourceConfig)
    # The sim-as-hardware bench (`mimictouch sim-driver`).
    sim_driver: SimDriverConfig = field(default_factory=SimDriverConfig)

    def validate(self, name: str = "hardware") -> None:
        _require(self.lcm_url.split("://")[0] in ("udpm", "memq", "tcpq") and "://" in self.lcm_url,
                 f"{name}.lcm_url", f"expected an LCM URL (udpm://..., memq://), got '{self.lcm_url}'")
        self.panda.validate(f"{name}.panda")
        self.gelsight.validate(f"{name}.gelsight")
        self.microphone.validate(f"{name}.microphone")
        self.sim_driver.validate(f"{name}.sim_driver")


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
    microphone: MicrophoneConfig = field(default_factory=MicrophoneConfig)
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
        _require(pc.time_step > 0, "plant_config.time_step",
                 f"must be > 0 (a discrete plant), got {pc.time_step}")
        _require(pc.contact_model in ("hydroelastic", "hydroelastic_with_fallback"),
                 "plant_config.contact_model",
                 f"touch is simulated by hydroelastic contact; got '{pc.contact_model}'")
        _require(pc.discrete_contact_approximation in ("sap", "similar", "lagged"),
                 "plant_config.discrete_contact_approximation",
                 "the arm driver uses the plant's implicit PD control, which needs a SAP-family "
                 f"solver (sap, similar, lagged); got '{pc.discrete_contact_approximation}'")
        _require(self.robot.command_period >= pc.time_step, "robot.command_period",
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


def LoadScenario(*, filename: str | Path | None = None, scenario_name: str | None = None,
                 scenario_text: str = "{}") -> Scenario:
    """Loads `scenario_name` from `filename`, then applies `scenario_text` (YAML) on top.

    Errors name the file, the scenario and the field.
    """
    scenario = Scenario()
    where = "scenario_text"
    try:
        if filename is not None:
            where = f"{filename}"
            raw = yaml_load(filename=str(filename))
            if scenario_name is None:
                raise ScenarioError(f"--scenario_name is required; {filename} names {sorted(raw)}")
            if scenario_name not in raw:
                raise ScenarioError(
                    f"no scenario '{scenario_name}'; the file names {sorted(raw)}")
            where = f"{filename} scenario '{scenario_name}'"
            _check_data(Scenario, raw[scenario_name], "")
            scenario = yaml_load_typed(schema=Scenario, filename=str(filename),
                                       child_name=scenario_name, defaults=scenario)
        where = "scenario_text"
        _check_data(Scenario, yaml_load(data=scenario_text) or {}, "")
        scenario = yaml_load_typed(schema=Scenario, data=scenario_text, defaults=scenario)
        scenario.validate()
    except ScenarioError as e:
        raise ScenarioError(f"{where}: {e}") from None
    except (RuntimeError, ValueError) as e:
        raise ScenarioError(f"{where}: {e}") from None
    return scenario
