"""benchmarks/handmade_residuals.py: its hand-written laws are what they say, inside the actor's
own class (the benchmark's figures are in docs/residual.md)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RotationMatrix

from mimictouch_drake.policies.residual.observation import ObservationNormalizer

spec = importlib.util.spec_from_file_location(
    "handmade_residuals", Path(__file__).parents[1] / "benchmarks" / "handmade_residuals.py")
handmade = importlib.util.module_from_spec(spec)
spec.loader.exec_module(handmade)


def _normalizer(whitened: bool = False) -> ObservationNormalizer:
    R_ref = RotationMatrix.MakeZRotation(0.7).multiply(RotationMatrix.MakeXRotation(np.pi)).matrix()
    return ObservationNormalizer(tactile_center=np.zeros(4), tactile_scale=2.0,
                                 audio_center=np.zeros(3), audio_scale=2.0, R_ref=R_ref,
                                 pose_center=[0.5, 0, 0.2, 0.01, -0.02, 0],
                                 pose_divisor=[0.05] * 3 + [0.1] * 3,
                                 tactile_basis=np.eye(4)[:2] if whitened else None)


def test_a_linear_law_goes_through_the_actor_exactly():
    rng = np.random.default_rng(0)
    W, b, x = rng.normal(size=(6, 30)), rng.normal(size=6), rng.normal(size=30)
    assert np.allclose(handmade.LinearActor(W, b).act(x), np.tanh(W @ x + b), atol=1e-5)


def test_push_is_the_same_downward_residual_from_every_observation():
    n = _normalizer()
    actor = handmade.LinearActor(*handmade.HandmadeLaw("push", 0.9, n))
    for x in np.random.default_rng(1).normal(size=(5, n.size)):
        assert np.allclose(actor.act(x), [0, 0, -0.9, 0, 0, 0], atol=1e-5)
    with pytest.raises(ValueError, match="push"):
        handmade.HandmadeLaw("push", 1.0, n)
    with pytest.raises(ValueError, match="residual"):
        handmade.HandmadeLaw("shove", 0.5, n)


@pytest.mark.parametrize("whitened", [False, True])
def test_damp_rotates_a_tilted_end_effector_back_toward_the_reference(whitened):
    n = _normalizer(whitened)
    actor = handmade.LinearActor(*handmade.HandmadeLaw("damp", 0.2, n))
    R_ref = RotationMatrix(n.R_ref)
    for axis in ([1, 0, 0], [0, 1, 0], [1, 1, 0]):
        tilt = RotationMatrix(AngleAxis(0.2, np.array(axis, float) / np.linalg.norm(axis)))
        X = RigidTransform(R_ref.multiply(tilt), [0.5, 0.0, 0.2])
        obs = n.observation(n.features(np.zeros(4), np.zeros(3), X), np.zeros(6), np.zeros(6))
        u = actor.act(obs)
        assert np.allclose(u[:3], 0)
        world_tilt = R_ref.matrix() @ (0.2 * np.array(axis, float) / np.linalg.norm(axis))
        assert np.dot(u[3:], world_tilt) < 0  # the correction turns against the tilt
