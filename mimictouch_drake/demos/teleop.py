"""Teleoperation baselines with the robot in the loop: a SpaceMouse operator and hand guiding.

Each demo runs the simulated station with an operator as the controller's policy, records the
robot's pose, touch and sound, and keeps, as the paper does for teleoperation, one sample every
1/5 s. A demo is *usable* by the paper's rule when the peg went in without slipping or falling
(the success function) within 100 recorded actions.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from mimictouch_drake.data.dataset import Trajectory
from mimictouch_drake.demos.alignment import make_trajectory
from mimictouch_drake.demos.teleop_operator import HAND_GUIDED, SPACEMOUSE, TeleopOperator
from mimictouch_drake.panda import PegBottomOffset
from mimictouch_drake.scenario import Scenario
from mimictouch_drake.simulation import InsertionEpisode

TELEOP_RATE_HZ = 5.0  # the paper records teleoperated demos at 5 Hz
USABLE_ACTIONS = 100  # the paper's usability rule: done within 100 recorded actions
OPERATORS = {"spacemouse": SPACEMOUSE, "handguided": HAND_GUIDED}  # their presets


@dataclass
class DemoResult:
    """One collected demo: its trajectory and what collecting it took."""

    trajectory: Trajectory
    success: bool  # the success function, at the end of the demo
    usable: bool  # success within USABLE_ACTIONS recorded actions
    sim_time_s: float  # how long the demo took, in simulated (operator) time
    wall_time_s: float


def Outcome(success: bool, usable: bool) -> str:
    """The dataset's outcome label: a success too slow to be usable is sub-optimal."""
    return "success" if usable else ("suboptimal" if success else "failure")


def CollectTeleopDemo(source: str, scenario: Scenario, *, scenario_name: str, seed: int,
                      time_limit: float = 30.0) -> DemoResult:
    """One teleoperated demo from `source` ("spacemouse" or "handguided") on `scenario`, its
    start pose and operator drawn from `seed`; the operator gives up after `time_limit` s."""
    if source not in OPERATORS:
        raise ValueError(f"source: expected one of {sorted(OPERATORS)}, got '{source}'")
    c = scenario.controller
    c.max_actions = int(round(time_limit * c.policy_rate))
    scenario.start.seed = seed
    operator = TeleopOperator(
        preset=OPERATORS[source], rate=c.policy_rate, hole_translation=scenario.fixture.translation,
        peg_bottom_offset=PegBottomOffset(scenario.peg), seed=seed)
    start = time.perf_counter()
    episode = InsertionEpisode(scenario, policy=operator, log_sensors=True)
    result = episode.run()
    success = result.outcome.success
    recorded_actions = int(result.sim_time_s * TELEOP_RATE_HZ + 1e-9)
    usable = success and recorded_actions <= USABLE_ACTIONS
    trajectory = make_trajectory(
        episode.streams(), source=source, outcome=Outcome(success, usable),
        scenario=scenario_name, seed=seed, calibration=np.eye(4), rate_hz=TELEOP_RATE_HZ)
    return DemoResult(trajectory, success, usable, result.sim_time_s,
                      time.perf_counter() - start)
