"""KnnPolicy at 15 Hz, and MakeKnnPolicy (encoders + kNN) as the controller's policy."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.common.value import Value
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource, LogVectorOutput, Sine
from pydrake.systems.sensors import ImageRgb8U

from mimictouch_drake.data.dataset import Trajectory
from mimictouch_drake.policies.knn.library import DemoLibrary
from mimictouch_drake.policies.knn.system import KnnPolicy, MakeKnnPolicy


def _poses(n, rng):
    X = np.tile(np.eye(4), (n, 1, 1))
    for i in range(n):
        X[i] = RigidTransform(RollPitchYaw(np.pi + rng.normal(0, 0.1), rng.normal(0, 0.1), 0),
                              [0.5, 0, 0.3] + rng.normal(0, 0.01, 3)).GetAsMatrix4()
    return X


def _library(dim=4, n=40, k=1, identity="", seed=0):
    rng = np.random.default_rng(seed)
    return DemoLibrary.from_keys(
        tactile=rng.standard_normal((n, dim)).astype(np.float32),
        audio=rng.standard_normal((n, dim)).astype(np.float32), X_WE=_poses(n, rng),
        actions=rng.normal(0, 0.002, (n, 6)), trajectory_ids=np.arange(n) // 10,
        serials=np.arange(n) % 10, k=k, encoders_identity=identity)


def test_identical_key_gives_its_own_action_after_the_first_step():
    lib = _library(k=1)
    i = 13
    policy = KnnPolicy(lib)
    context = policy.CreateDefaultContext()
    policy.GetInputPort("y_T").FixValue(context, lib.normalized_keys("tactile")[i] * lib.scales["tactile"])
    policy.GetInputPort("y_A").FixValue(context, lib.normalized_keys("audio")[i] * lib.scales["audio"])
    X = RigidTransform(_poses(40, np.random.default_rng(0))[i])
    policy.GetInputPort("X_WE").FixValue(context, X)
    simulator = Simulator(policy, context)
    simulator.Initialize()
    np.testing.assert_array_equal(policy.GetOutputPort("action").Eval(context), np.zeros(6))
    np.testing.assert_array_equal(policy.GetOutputPort("neighbor_serials").Eval(context), [-1.0])
    simulator.AdvanceTo(0.01)  # the step at t = 0
    np.testing.assert_allclose(policy.GetOutputPort("action").Eval(context), lib.actions[i],
                               rtol=1e-12, atol=0)
    assert policy.GetOutputPort("neighbor_serials").Eval(context).tolist() == [float(lib.serials[i])]


def test_action_changes_only_at_policy_steps():
    lib = _library(k=3)
    builder = DiagramBuilder()
    policy = builder.AddSystem(KnnPolicy(lib, rate=15.0))
    # Embeddings that move all the time, so that every step sees new neighbours.
    y_T = builder.AddSystem(Sine(2.0 * np.ones(4), 2 * np.pi * np.array([0.7, 1.1, 1.9, 2.3]),
                                 np.zeros(4), 4))
    y_A = builder.AddSystem(Sine(2.0 * np.ones(4), 2 * np.pi * np.array([1.3, 0.5, 2.9, 1.7]),
                                 np.ones(4), 4))
    X = builder.AddSystem(ConstantValueSource(Value(RigidTransform(_poses(1, np.random.default_rng(1))[0]))))
    builder.Connect(y_T.get_output_port(0), policy.GetInputPort("y_T"))
    builder.Connect(y_A.get_output_port(0), policy.GetInputPort("y_A"))
    builder.Connect(X.get_output_port(0), policy.GetInputPort("X_WE"))
    logger = LogVectorOutput(policy.GetOutputPort("action"), builder, publish_period=1e-3)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(2.0)
    log = logger.FindLog(simulator.get_context())
    t, a = log.sample_times(), log.data().T
    changed = t[1:][np.any(a[1:] != a[:-1], axis=1)]
    assert len(changed) >= 10  # the action does change...
    # ...but only at the 15 Hz steps: first seen by the 1 ms log within 1 ms after a step.
    since_step = changed - np.floor(changed * 15.0 + 1e-6) / 15.0
    assert np.all((since_step > -1e-9) & (since_step < 1e-3 + 1e-9)), changed


def test_bad_library_and_rate_are_named():
    with pytest.raises(ValueError, match="DemoLibrary"):
        KnnPolicy(object())
    with pytest.raises(ValueError, match="rate"):
        KnnPolicy(_library(), rate=0.0)


@pytest.fixture(scope="module")
def encoders():
    from mimictouch_drake.learning.encoders import Encoders

    return Encoders.random(profile="cpu", seed=0)


def _trajectory(rng, T, seed, rate_hz=15.0, size=(240, 320)):
    X = _poses(T, rng)
    X[:, :3, 3] = [0.5, 0.0, 0.3] - np.outer(np.arange(T), [0, 0, 0.002])
    X[:, :3, :3] = X[0, :3, :3]
    action = np.zeros((T, 6))
    action[:-1, :3] = np.diff(X[:, :3, 3], axis=0)
    return Trajectory(time=np.arange(T) / rate_hz, X_WE=X,
                      tactile=rng.integers(0, 256, (T, *size, 3), dtype=np.uint8),
                      audio=rng.normal(0, 0.05, (T, 22050)).astype(np.float32), action=action,
                      serial=np.arange(T), phase=np.zeros(T, np.int8), source="human",
                      outcome="success", scenario="Default", seed=seed, rate_hz=rate_hz)


@pytest.mark.slow
def test_make_knn_policy_in_the_controller_reproduces_a_demo_sample(encoders, scenario_file):
    from mimictouch_drake.controller import MakeController
    from mimictouch_drake.scenario import LoadScenario

    rng = np.random.default_rng(4)
    trajectories = [_trajectory(rng, 3, seed) for seed in range(2)]
    lib = DemoLibrary.build(trajectories, encoders, k=1)
    assert lib.encoders_identity == encoders.identity and len(lib) == 6
    policy = MakeKnnPolicy(lib, encoders)
    controller = MakeController(LoadScenario(filename=scenario_file, scenario_name="Default"),
                                policy=policy)
    names = {controller.get_input_port(i).get_name() for i in range(controller.num_input_ports())}
    assert {"ee.X_WE", "tactile.image", "audio.window", "panda.state_estimated"} <= names

    traj, i = trajectories[1], 1
    context = policy.CreateDefaultContext()
    image = ImageRgb8U(320, 240)
    image.mutable_data[:] = traj.tactile[i]
    policy.GetInputPort("tactile.image").FixValue(context, image)
    policy.GetInputPort("audio.window").FixValue(context, traj.audio[i])
    policy.GetInputPort("X_WE").FixValue(context, RigidTransform(traj.X_WE[i]))
    simulator = Simulator(policy, context)
    simulator.AdvanceTo(0.01)
    np.testing.assert_allclose(policy.GetOutputPort("action").Eval(context), traj.action[i],
                               rtol=1e-12, atol=1e-15)
    assert policy.GetOutputPort("neighbor_serials").Eval(context).tolist() == [1.0]


def test_library_of_other_encoders_is_refused(encoders):
    lib = _library(dim=encoders.tactile_dim, identity="random-cpu-7")
    with pytest.raises(ValueError, match="random-cpu-7.*random-cpu-0"):
        MakeKnnPolicy(lib, encoders)


def test_a_library_holds_one_rate_and_a_policy_of_another_rate_refuses_it(encoders, tmp_path):
    """A 5 Hz teleoperation action is a third of a second's motion: replayed at 15 Hz it would
    run three times as fast. Mixed rates are refused naming the trajectories, a dataset at
    another rate than asked for is refused, and the rate survives the file."""
    rng = np.random.default_rng(5)
    fast = [_trajectory(rng, 3, seed, size=(24, 32)) for seed in range(2)]
    slow = [_trajectory(rng, 3, seed, rate_hz=5.0, size=(24, 32)) for seed in range(2, 4)]
    with pytest.raises(ValueError, match=r"different rates \(5 Hz: trajectories \[2, 3\]; "
                                         r"15 Hz: trajectories \[0, 1\]\)"):
        DemoLibrary.build(fast + slow, encoders, k=1)
    with pytest.raises(ValueError, match="5 Hz, the library is for a 15 Hz policy"):
        DemoLibrary.build(slow, encoders, k=1, trajectory_ids=[2, 3], rate_hz=15.0)
    library = DemoLibrary.load(DemoLibrary.build(slow, encoders, k=1).save(tmp_path / "l.npz"))
    assert library.rate_hz == 5.0 and DemoLibrary.build(fast, encoders, k=1).rate_hz == 15.0
    with pytest.raises(ValueError, match="5 Hz demonstrations.*policy runs at 15 Hz"):
        KnnPolicy(library, rate=15.0)
    assert KnnPolicy(library, rate=5.0).GetOutputPort("action").size() == 6
