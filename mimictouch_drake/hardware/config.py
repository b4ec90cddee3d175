"""The scenario's `hardware` section: the Panda and its hand over LCM, the GelSight Mini camera,
the contact microphone, and the sim-as-hardware bench.

`HardwareConfig` is what `HardwareStation` and the bench (`mimictouch_drake.bench`) read;
the scenario holds one, so a YAML scenario file configures a real robot as it does a simulated one.
"""

import math
from dataclasses import dataclass, field

from mimictouch_drake.validation import require, require_vector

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
            require(bool(getattr(self, key)), f"{name}.{key}", "must not be empty")
        require(self.clock in CLOCKS, f"{name}.clock",
                 f"expected one of {list(CLOCKS)}, got '{self.clock}'")
        for key in ("expire_sec", "status_timeout", "hand_command_period", "hand_max_width"):
            value = getattr(self, key)
            require(math.isfinite(value) and value > 0, f"{name}.{key}", f"must be > 0, got {value}")
        require(self.status_wait_timeout >= 0, f"{name}.status_wait_timeout",
                 f"must be >= 0 s, got {self.status_wait_timeout}")
        require(math.isfinite(self.hand_max_force) and 0 < self.hand_max_force <= 140,
                 f"{name}.hand_max_force", f"must be in (0, 140] N, got {self.hand_max_force}")
        for key in ("position_lower", "position_upper", "velocity_limit"):
            require_vector(getattr(self, key), 7, f"{name}.{key}")
        require(all(lo < hi for lo, hi in zip(self.position_lower, self.position_upper)),
                 f"{name}.position_lower", "must be below position_upper for every joint")
        require(all(v > 0 for v in self.velocity_limit), f"{name}.velocity_limit",
                 "every limit must be > 0 rad/s")
        require_vector(self.workspace_lower, 3, f"{name}.workspace_lower")
        require_vector(self.workspace_upper, 3, f"{name}.workspace_upper")
        require(all(lo < hi for lo, hi in zip(self.workspace_lower, self.workspace_upper)),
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
        require(self.source in ("device", "video", "images"), f"{name}.source",
                 f"expected 'device', 'video' or 'images', got '{self.source}'")
        require(bool(self.device), f"{name}.device", "must name a camera, a video or a folder")
        require(len(self.crop) == 4 and all(x >= 0 for x in self.crop), f"{name}.crop",
                 f"expected [x, y, width, height] with entries >= 0, got {self.crop}")
        require((self.crop[2] > 0) == (self.crop[3] > 0), f"{name}.crop",
                 "width and height must both be > 0 (or all four entries 0: no crop)")
        require(self.background_frames >= 1, f"{name}.background_frames",
                 f"must be >= 1, got {self.background_frames}")
        require(self.frame_timeout > 0, f"{name}.frame_timeout",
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
        require(self.source in ("device", "wav"), f"{name}.source",
                 f"expected 'device' or 'wav', got '{self.source}'")
        require(self.source != "wav" or bool(self.device), f"{name}.device",
                 "must name the WAV file when source is 'wav'")
        require(math.isfinite(self.device_sample_rate) and self.device_sample_rate > 0,
                 f"{name}.device_sample_rate", f"must be > 0 Hz, got {self.device_sample_rate}")
        require(self.channel >= 0, f"{name}.channel", f"must be >= 0, got {self.channel}")


@dataclass
class SimDriverConfig:
    # Period of the sim driver's status messages, s (the real driver: 1 ms).
    status_period: float = 0.005
    # Period of the sim hand driver's status messages, s.
    hand_status_period: float = 0.05

    def validate(self, name: str = "hardware.sim_driver") -> None:
        for key in ("status_period", "hand_status_period"):
            value = getattr(self, key)
            require(math.isfinite(value) and value > 0, f"{name}.{key}", f"must be > 0 s, got {value}")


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
        require(self.lcm_url.split("://")[0] in ("udpm", "memq", "tcpq") and "://" in self.lcm_url,
                 f"{name}.lcm_url", f"expected an LCM URL (udpm://..., memq://), got '{self.lcm_url}'")
        self.panda.validate(f"{name}.panda")
        self.gelsight.validate(f"{name}.gelsight")
        self.microphone.validate(f"{name}.microphone")
        self.sim_driver.validate(f"{name}.sim_driver")
