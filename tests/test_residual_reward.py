"""The residual policy's reward terms against hand-computed values (policies/residual/reward.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mimictouch_drake.policies.residual.reward import (AxisAngle, Blocked, BlockingPenalty,
                                                       DistanceReward, GaussianKL, LostGraspCharge,
                                                       NeighbourGaussian, OrientationReward, Reward,
                                                       RewardConfig, SlipPenalty)


def test_distance_reward_is_one_at_the_target_and_falls_with_tanh_of_ten_times_the_metres():
    assert DistanceReward(0.0) == 1.0
    # tanh(0.1) = 0.0996679946249558
    assert DistanceReward(0.01) == pytest.approx(1 - 0.0996679946249558, abs=1e-15)
    # tanh(1) = 0.7615941559557649
    assert DistanceReward(0.1) == pytest.approx(0.2384058440442351, abs=1e-15)


def test_orientation_reward_uses_seven_and_a_half_times_the_angle():
    assert OrientationReward(0.0) == 1.0
    # tanh(0.75) = 0.6351489523872873
    assert OrientationReward(0.1) == pytest.approx(0.3648510476127127, abs=1e-15)
    assert AxisAngle([0, 0, 1], [0, 1, 1]) == pytest.approx(math.pi / 4, abs=1e-15)
    assert AxisAngle([0, 0, 2], [0, 0, 1]) == 0.0


def test_blocked_needs_a_lead_at_every_step_and_no_motion():
    still = np.tile([0.5, 0.0, 0.1], (8, 1))
    assert Blocked([0.003] * 8, still, tolerance=0.002)
    assert not Blocked([0.003] * 7 + [0.001], still, tolerance=0.002)  # followed at the end
    moving = still + np.outer(np.arange(8), [0.0, 0.0, -0.001])  # 7 mm down over the window
    assert not Blocked([0.003] * 8, moving, tolerance=0.002)
    assert BlockingPenalty(True) == 0.2 and BlockingPenalty(False) == 0.0


def test_slip_is_a_normalized_jump_of_half_the_library_diameter():
    # ||(0.3, 0.4)|| = 0.5
    assert SlipPenalty([0.3, 0.4], [0.0, 0.0], scale=1.0) == 0.5
    assert SlipPenalty([0.3, 0.4], [0.0, 0.0], scale=2.0) == 0.0  # 0.25 after normalization
    assert SlipPenalty([0.3, 0.4], None, scale=1.0) == 0.0


def test_neighbour_gaussian_is_the_softmax_weighted_mean_and_variance_with_a_floor():
    actions = np.array([[1.0] * 6, [3.0] * 6])
    # distances 0 and ln 3: weights 1 and 1/3, normalized 0.75 and 0.25
    mean, var = NeighbourGaussian(actions, [0.0, math.log(3.0)], std_floor=[0.1] * 6)
    np.testing.assert_allclose(mean, 1.5, rtol=1e-14)
    np.testing.assert_allclose(var, 0.75, rtol=1e-14)  # 0.75 * 0.25 + 0.25 * 2.25
    mean, var = NeighbourGaussian(actions[:1], [0.4], std_floor=[0.1] * 6)
    np.testing.assert_allclose(var, 0.01, rtol=1e-14)  # one neighbour: the floor


def test_gaussian_kl_of_two_one_dimensional_gaussians():
    # KL(N(0, 1) || N(1, 2)) = 0.5 (ln 2 + (1 + 1) / 2 - 1) = 0.5 ln 2
    assert GaussianKL([0.0], [1.0], [1.0], [2.0]) == pytest.approx(0.5 * math.log(2.0), abs=1e-15)
    assert GaussianKL([0.3, 1.0], [2.0, 0.5], [0.3, 1.0], [2.0, 0.5]) == 0.0
    # dimensions add: twice the first
    assert GaussianKL([0.0, 0.0], [1.0, 1.0], [1.0, 1.0], [2.0, 2.0]) == pytest.approx(
        math.log(2.0), abs=1e-15)


def test_reward_is_exactly_one_on_success_and_the_weighted_sum_otherwise():
    config = RewardConfig()
    assert (config.alpha, config.beta, config.gamma) == (0.5, 0.3, 0.2)
    assert Reward(success=True, kl=3.0, d=0.1, o=0.1, c=0.2, s=0.5, config=config) == 1.0
    # -0.5 * 0.2 + 0.3 * 0.5 + 0.2 * 0.25 - 0.2 - 0 = -0.1
    assert Reward(success=False, kl=0.2, d=0.5, o=0.25, c=0.2, s=0.0,
                  config=config) == pytest.approx(-0.1, abs=1e-15)
    assert Reward(success=False, kl=0.0, d=1.0, o=1.0, c=0.0, s=0.5,
                  config=config) == pytest.approx(0.0, abs=1e-15)
    # with the offset -(beta + gamma), the best unsuccessful step pays 0
    costly = RewardConfig(step_offset=-0.5)
    assert Reward(success=False, kl=0.0, d=1.0, o=1.0, c=0.0, s=0.0,
                  config=costly) == pytest.approx(0.0, abs=1e-15)
    assert Reward(success=True, kl=0.0, d=1.0, o=1.0, c=0.0, s=0.0, config=costly) == 1.0


def test_losing_the_peg_costs_the_offset_of_every_step_not_taken():
    costly = RewardConfig(step_offset=-0.5)
    assert LostGraspCharge(60, costly) == pytest.approx(-30.0, abs=1e-15)
    assert LostGraspCharge(0, costly) == 0.0 and LostGraspCharge(-3, costly) == 0.0
    assert LostGraspCharge(60, RewardConfig()) == 0.0  # the paper's formula: no charge
    # With every step paying -0.25 (offset -0.5, the shaped terms 0.25), dropping the peg at step
    # 40 of 100 no longer beats trying to the end, and succeeding at step 60 beats both.
    step = -0.25
    dropped = 40 * step + LostGraspCharge(60, costly)
    tried = 100 * step
    succeeded = 59 * step + Reward(success=True, kl=0.0, d=1.0, o=1.0, c=0.0, s=0.0,
                                   config=costly)
    assert dropped < tried < succeeded
    # without the charge, dropping would have been the best of the three failures' ways out
    assert 40 * step > tried


def test_reward_config_names_the_bad_field():
    with pytest.raises(ValueError, match="reward.alpha"):
        RewardConfig(alpha=-1.0)
    with pytest.raises(ValueError, match="reward.std_floor"):
        RewardConfig(std_floor=[0.0] * 6)
    with pytest.raises(ValueError, match="reward.blocked_time"):
        RewardConfig(blocked_time=0.0)
