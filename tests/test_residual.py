"""ResidualPolicy (policies/residual/system.py): zero when fresh, within the limits at its
extremes, its observation and timing; in the closed loop a fresh residual is the kNN policy."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from pydrake.common.value import Value
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource

from mimictouch_drake.policies.residual.actor import RESIDUAL_LIMITS, ResidualActor
from mimictouch_drake.policies.residual.observation import ACTION_SCALE, ObservationNormalizer
from mimictouch_drake.policies.residual.system import ResidualPolicy
from mimictouch_drake.systems.action_composer import ActionComposer

DIM = 4


def _normalizer(dim=DIM):
    rng = np.random.default_rng(0)
    return ObservationNormalizer(tactile_center=rng.normal(size=dim), tactile_scale=2.0,
                                 audio_center=rng.normal(size=dim), audio_scale=3.0,
                                 R_ref=RollPitchYaw(np.pi, 0, 0).ToRotationMatrix().matrix(),
                                 pose_center=[0.5, 0.0, 0.2, 0.0, 0.0, 0.0],
                                 pose_divisor=[0.05] * 3 + [0.1] * 3)


def _extreme_actor(normalizer, signs):
    actor = ResidualActor(obs_size=normalizer.size, hidden=(8,)).zero_last_layer()
    with torch.no_grad():
        actor.mu.bias.copy_(torch.as_tensor(50.0 * np.asarray(signs), dtype=torch.float32))
    return actor


def _loop(residual, a_o, *, y_T=None, y_A=None):
    """ResidualPolicy with constant inputs, feeding an ActionComposer with the offline a_o."""
    rng = np.random.default_rng(1)
    builder = DiagramBuilder()
    builder.AddNamedSystem("residual", residual)
    composer = builder.AddSystem(ActionComposer())
    offline = builder.AddSystem(ConstantVectorSource(a_o))
    X = RigidTransform(RollPitchYaw(np.pi, 0.02, 0.1), [0.52, 0.01, 0.2])
    pose = builder.AddSystem(ConstantValueSource(Value(X)))
    yT = builder.AddSystem(ConstantVectorSource(rng.normal(size=DIM) if y_T is None else y_T))
    yA = builder.AddSystem(ConstantVectorSource(rng.normal(size=DIM) if y_A is None else y_A))
    builder.Connect(offline.get_output_port(), residual.GetInputPort("offline_action"))
    builder.Connect(offline.get_output_port(), composer.GetInputPort("offline_action"))
    builder.Connect(residual.GetOutputPort("residual_action"),
                    composer.GetInputPort("residual_action"))
    builder.Connect(pose.get_output_port(), residual.GetInputPort("X_WE"))
    builder.Connect(yT.get_output_port(), residual.GetInputPort("y_T"))
    builder.Connect(yA.get_output_port(), residual.GetInputPort("y_A"))
    builder.ExportOutput(composer.GetOutputPort("action"), "action")
    builder.ExportOutput(residual.GetOutputPort("observation"), "observation")
    diagram = builder.Build()
    return diagram, X


def test_a_fresh_residual_outputs_exactly_zero():
    normalizer = _normalizer()
    actor = ResidualActor(obs_size=normalizer.size).zero_last_layer()
    a_o = np.array([0.002, -0.001, -0.004, 0.01, 0.0, -0.02])
    diagram, _ = _loop(ResidualPolicy(normalizer=normalizer, actor=actor), a_o)
    simulator = Simulator(diagram)
    for t in (0.01, 0.1, 0.3):
        simulator.AdvanceTo(t)
        residual = diagram.GetSubsystemByName("residual")
        out = residual.GetOutputPort("residual_action").Eval(
            residual.GetMyContextFromRoot(simulator.get_context()))
        assert np.array_equal(out, np.zeros(6))
        assert np.array_equal(diagram.GetOutputPort("action").Eval(simulator.get_context()), a_o)


@pytest.mark.parametrize("signs", [[1] * 6, [-1] * 6, [1, -1, 1, -1, -1, 1]])
def test_an_actor_at_its_extremes_moves_the_action_at_most_the_limits_beyond_the_offline_one(signs):
    normalizer = _normalizer()
    a_o = np.array([0.004, -0.003, -0.006, 0.03, -0.02, 0.05])
    diagram, _ = _loop(ResidualPolicy(normalizer=normalizer,
                                      actor=_extreme_actor(normalizer, signs)), a_o)
    simulator = Simulator(diagram)
    context = simulator.get_context()
    assert np.array_equal(diagram.GetOutputPort("action").Eval(context), a_o)  # before a tick
    simulator.AdvanceTo(0.2)
    excess = diagram.GetOutputPort("action").Eval(context) - a_o
    assert np.all(np.abs(excess) <= RESIDUAL_LIMITS * (1 + 1e-12))
    # tanh(50) is 1 in float32: the residual sits exactly at its limits, with the actor's signs
    np.testing.assert_allclose(excess, np.asarray(signs) * RESIDUAL_LIMITS, rtol=1e-9)
    assert RESIDUAL_LIMITS[0] == pytest.approx(0.0015) and RESIDUAL_LIMITS[3] == pytest.approx(
        np.radians(3.0))


def test_the_observation_holds_the_tick_s_inputs_the_offline_action_and_the_applied_action():
    normalizer = _normalizer()
    signs = [1, -1, 1, -1, 1, -1]
    a_o = np.array([0.004, -0.003, -0.006, 0.03, -0.02, 0.05])
    y_T, y_A = np.arange(DIM) + 1.0, -np.arange(DIM) * 2.0
    residual = ResidualPolicy(normalizer=normalizer, actor=_extreme_actor(normalizer, signs))
    diagram, X = _loop(residual, a_o, y_T=y_T, y_A=y_A)
    simulator = Simulator(diagram)
    context = simulator.get_context()
    simulator.AdvanceTo(0.01)  # the tick at 0 applies a_o (constant here) + a zero residual
    obs = diagram.GetOutputPort("observation").Eval(context)
    np.testing.assert_allclose(obs[:DIM], (y_T - normalizer.tactile_center) / 2.0, rtol=1e-6)
    np.testing.assert_allclose(obs[DIM:2 * DIM], (y_A - normalizer.audio_center) / 3.0, rtol=1e-6)
    np.testing.assert_allclose(obs[-12:-6], a_o / ACTION_SCALE, rtol=1e-6)
    np.testing.assert_allclose(obs[-6:], a_o / ACTION_SCALE, rtol=1e-6)
    # pose: translation (0.52, 0.01, 0.2) centred and scaled; the tilt of 0.02 rad about x... y
    np.testing.assert_allclose(obs[2 * DIM:2 * DIM + 3], [0.4, 0.2, 0.0], atol=1e-6)
    simulator.AdvanceTo(1 / 15 + 0.01)  # the second tick stores what the first period applied
    obs = diagram.GetOutputPort("observation").Eval(context)
    np.testing.assert_allclose(obs[-6:], (a_o + np.asarray(signs) * RESIDUAL_LIMITS) / ACTION_SCALE,
                               rtol=1e-6)


def test_whitened_components_give_the_embeddings_unit_variance_over_their_keys():
    """The observation's embedding parts as whitened principal components: over the keys they
    were computed from, each component has mean 0 and variance 1 and the components are
    uncorrelated; the first component is the keys' direction of largest spread."""
    from mimictouch_drake.policies.residual.observation import WhitenedDirections

    rng = np.random.default_rng(3)
    spread = np.array([0.02, 0.01, 0.003, 0.0005] + [1e-5] * 4)  # tiny, like the embeddings
    y_T = rng.normal(size=(300, 8)) * spread
    y_A = rng.normal(size=(300, 8)) * spread[::-1]
    X = [RigidTransform(RollPitchYaw(np.pi, 0.01 * i % 0.05, 0.0), [0.5 + 0.001 * i, 0.0, 0.2])
         for i in range(300)]
    full = ObservationNormalizer.from_samples(y_T, y_A, [x.GetAsMatrix4() for x in X])
    pca = ObservationNormalizer.from_samples(y_T, y_A, [x.GetAsMatrix4() for x in X],
                                             components=3)
    assert full.size == 8 + 8 + 6 + 12 and pca.size == 3 + 3 + 6 + 12
    features = np.array([pca.features(t, a, x) for t, a, x in zip(y_T, y_A, X)])
    parts = features[:, :6]
    np.testing.assert_allclose(parts.mean(axis=0), 0.0, atol=1e-9)
    np.testing.assert_allclose(np.cov(parts[:, :3].T), np.eye(3), atol=1e-9)
    np.testing.assert_allclose(np.cov(parts[:, 3:].T), np.eye(3), atol=1e-9)
    assert abs(pca.tactile_basis[0, 0]) > 0.99 * np.linalg.norm(pca.tactile_basis[0])
    assert abs(pca.audio_basis[0, 7]) > 0.99 * np.linalg.norm(pca.audio_basis[0])
    # the pose part is the full normalizer's; the file round-trips
    np.testing.assert_allclose(features[:, 6:], [full.features(t, a, x)[16:]
                                                 for t, a, x in zip(y_T, y_A, X)])
    again = ObservationNormalizer.from_dict(pca.to_dict())
    np.testing.assert_allclose(again.features(y_T[5], y_A[5], X[5]), features[5])
    # fewer keys than components: as many as their rank; nonsense is named
    assert len(WhitenedDirections(y_T[:3], 16)) == 2
    with pytest.raises(ValueError, match="components: must be an integer >= 1"):
        WhitenedDirections(y_T, 0)
    with pytest.raises(ValueError, match="tactile_basis: expected finite"):
        ObservationNormalizer(**{**pca.to_dict(), "tactile_basis": np.ones((3, 5))})


def test_bad_sizes_and_rates_are_named():
    normalizer = _normalizer()
    with pytest.raises(ValueError, match="actor takes 7 inputs"):
        ResidualPolicy(normalizer=normalizer, actor=ResidualActor(obs_size=7))
    with pytest.raises(ValueError, match="rate"):
        ResidualPolicy(normalizer=normalizer, rate=0.0)
    with pytest.raises(ValueError, match="observation.tactile_scale"):
        ObservationNormalizer(tactile_center=[0.0], tactile_scale=0.0, audio_center=[0.0],
                              audio_scale=1.0, R_ref=np.eye(3), pose_center=np.zeros(6),
                              pose_divisor=np.ones(6))


def test_without_an_actor_the_residual_is_the_scaled_command():
    normalizer = _normalizer()
    residual = ResidualPolicy(normalizer=normalizer)
    diagram, _ = _loop(residual, np.zeros(6))
    context = diagram.CreateDefaultContext()
    command = np.array([0.5, -1.0, 2.0, 0.0, 0.25, -3.0])
    residual.GetInputPort("residual.command").FixValue(
        residual.GetMyMutableContextFromRoot(context), command)
    simulator = Simulator(diagram, context)
    simulator.AdvanceTo(0.01)
    np.testing.assert_allclose(diagram.GetOutputPort("action").Eval(context),
                               np.clip(command, -1, 1) * RESIDUAL_LIMITS, rtol=1e-12)


def test_sb3_actor_weights_copy_into_the_inference_actor():
    from gymnasium import spaces
    from stable_baselines3.sac.policies import Actor
    from torch import nn

    obs_space = spaces.Box(-np.inf, np.inf, (10,), np.float32)
    sb3 = Actor(obs_space, spaces.Box(-1, 1, (6,), np.float32), net_arch=[16, 8],
                features_extractor=nn.Flatten(), features_dim=10)
    actor = ResidualActor.from_sb3(sb3)
    obs = torch.randn(5, 10)
    with torch.no_grad():
        expected = sb3(obs, deterministic=True)
        np.testing.assert_allclose(actor(obs).numpy(), expected.numpy(), rtol=1e-6, atol=1e-7)
