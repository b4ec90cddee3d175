"""The closed loop: the action changes only at the 15 Hz policy steps; IK keeps the joint limits."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.framework import EventStatus

from mimictouch_drake.scenario import RolloutScenario
from mimictouch_drake.policies.open_loop import OpenLoopPolicy
from mimictouch_drake.scenario import LoadScenario
from mimictouch_drake.simulation import InsertionEpisode
from mimictouch_drake.systems.differential_ik import POSITION_MARGIN


def _record(episode: InsertionEpisode, also=None):
    """Runs the episode, recording the controller's action and joint command after every step
    (and calling `also` with the root context, when given)."""
    controller = episode.diagram.GetSubsystemByName("controller")
    station = episode.diagram.GetSubsystemByName("station")
    times, actions, commands, measured = [], [], [], []

    def monitor(root_context):
        c = controller.GetMyContextFromRoot(root_context)
        times.append(root_context.get_time())
        actions.append(controller.GetOutputPort("action").Eval(c).copy())
        commands.append(controller.GetOutputPort("panda.position").Eval(c).copy())
        measured.append(station.GetOutputPort("panda.state_estimated").Eval(
            station.GetMyContextFromRoot(root_context))[:7].copy())
        if also is not None:
            also(root_context)
        return EventStatus.Succeeded()

    episode.simulator.set_monitor(monitor)
    episode.run()
    return np.array(times), np.array(actions), np.array(commands), np.array(measured)


def _changes_only_at_policy_steps(times, actions, rate):
    """Drake applies the discrete updates of time t at the start of the step from t, so a change
    first seen after a step must come from a step that began at a policy time k / rate."""
    changed = np.flatnonzero(np.any(np.diff(actions, axis=0) != 0, axis=1))
    assert len(changed) > 5, "the policy hardly acted: nothing to check"
    steps = times[changed] * rate
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
    return changed


def test_ik_keeps_the_joint_limits_when_the_policy_asks_for_more(scenario_file):
    """An open-loop policy yawing 3 to 4 degrees per step would turn joint 7 past its limit
    (3.6 rad away) within 70 steps; differential IK stops it at the limit less its margin. Its
    action changes every step, and the controller's action only at the policy steps."""
    scenario = RolloutScenario(LoadScenario(filename=scenario_file, scenario_name="Default",
                                            scenario_text="{controller: {max_actions: 80}}"), 3)
    actions = np.zeros((80, 6))
    actions[:, 5] = np.linspace(0.05, 0.07, 80)
    episode = InsertionEpisode(scenario, policy=OpenLoopPolicy(actions=actions), sensors=False)
    times, applied, commands, measured = _record(episode)
    _changes_only_at_policy_steps(times, applied, scenario.controller.policy_rate)
    plant = episode.diagram.GetSubsystemByName("controller").GetSubsystemByName(
        "differential_ik").control_plant
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    assert np.all(commands >= lower + POSITION_MARGIN - 1e-9)
    assert np.all(commands <= upper - POSITION_MARGIN + 1e-9)
    assert np.all(measured >= lower) and np.all(measured <= upper)
    # The yaw really drove joint 7 to its (margined) limit: the limit did the stopping.
    assert max(commands[:, 6].max() - (upper[6] - POSITION_MARGIN),
               (lower[6] + POSITION_MARGIN) - commands[:, 6].min()) > -1e-3


@pytest.mark.slow
def test_the_knn_controller_acts_only_at_policy_steps_from_what_the_station_senses(scenario_file):
    """The whole controller (encoders, kNN, composer, integrator, IK) on the station's tactile
    image and audio window: its action changes only at 15 Hz steps, and it is the library's
    prediction for what the encoders make of the station's outputs at that step."""
    from test_rollouts import _descent, _trajectory

    from mimictouch_drake.learning.encoders import Encoders
    from mimictouch_drake.policies.knn.library import DemoLibrary
    from mimictouch_drake.policies.knn.system import MakeKnnPolicy

    traj = _trajectory(_descent(n=10, step=0.006))
    rng = np.random.default_rng(0)
    traj.tactile = rng.integers(0, 255, (len(traj), 240, 320, 3), dtype=np.uint8)
    traj.audio = rng.normal(0, 0.01, (len(traj), 22050)).astype(np.float32)
    encoders = Encoders.random(profile="cpu", seed=0)
    library = DemoLibrary.build([traj], encoders, k=3)
    scenario = RolloutScenario(LoadScenario(filename=scenario_file, scenario_name="Default",
                                            scenario_text="{controller: {max_actions: 12}}"), 1)
    episode = InsertionEpisode(scenario, policy=MakeKnnPolicy(library, encoders))
    controller = episode.diagram.GetSubsystemByName("controller")
    graph = controller.GetGraphvizString(max_depth=2)
    for name in ("tactile_encoder", "audio_encoder", "knn_policy", "action_composer",
                 "pose_target_integrator", "differential_ik"):
        assert name in graph
    station = episode.diagram.GetSubsystemByName("station")
    rate = scenario.controller.policy_rate
    # policy step k -> what it reads of the station: the pose and the audio window as the step's
    # updates begin (the monitor at t), and the tactile frame of t, which the sensor's
    # unrestricted update makes at t before the policy's discrete update reads it (so the
    # monitor sees it after t, in the next step)
    seen = {}

    def snapshot(root_context):
        t = root_context.get_time()
        sc = station.GetMyContextFromRoot(root_context)
        k = int(np.floor(t * rate + 1e-9))
        if abs(t * rate - k) < 1e-9 and k not in seen:
            seen[k] = {"window": np.array(station.GetOutputPort("audio.window").Eval(sc),
                                          dtype=np.float32),
                       "X_WE": station.GetOutputPort("ee.X_WE").Eval(sc).GetAsMatrix4()}
        elif k in seen and "image" not in seen[k]:
            seen[k]["image"] = station.GetOutputPort("tactile.image").Eval(sc).data[:, :, :3].copy()

    times, actions, _, _ = _record(episode, also=snapshot)
    _changes_only_at_policy_steps(times, actions, rate)
    # The action after step k is the library's prediction for what the encoders make of the
    # station's outputs at step k (Drake's updates at t read the values from before t).
    for k in (3, 7, 11):
        image, window, X_WE = seen[k]["image"], seen[k]["window"], seen[k]["X_WE"]
        expected, _, _ = library.query(encoders.embed_tactile(image[None])[0],
                                       encoders.embed_audio(window[None])[0], X_WE)
        after = np.flatnonzero(times > k / rate + 1e-9)[0]
        assert np.any(expected != 0)
        np.testing.assert_allclose(actions[after], expected, atol=1e-9)
