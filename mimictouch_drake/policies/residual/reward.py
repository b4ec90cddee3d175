"""The residual policy's reward (the paper's appendix "RL Reward Design"), one small function a term.

    R = 1                                                   on success
    R = -alpha * KL(P || Q) + beta * d + gamma * o - c - s  otherwise

with alpha = 0.5, beta = 0.3, gamma = 0.2 and

* d = 1 - tanh(10 * distance): the distance (m) from the peg's bottom centre to the target, the
  hole's centre at the success depth;
* o = 1 - tanh(7.5 * angle): the angle (rad) between the peg's axis and the hole's axis;
* c = 0.2 when the commanded motion is blocked: for the last 0.5 s the end-effector has led its
  target by at least `tolerance` at every policy step and has moved less than `tolerance`;
* s = 0.5 when the tactile embedding jumps: ||y_T,t - y_T,t-1|| >= 0.5 after the library's
  normalization (its largest pairwise distance is 1): a slip;
* KL(P || Q): P the executed action's distribution (SAC's Gaussian over a_o + a_r, per component),
  Q the demonstrations' (a Gaussian over the k neighbours' actions: their softmax-weighted mean and
  variance), both variances floored at `std_floor` squared.

Where the paper is ambiguous these are our choices (README, "Residual SAC"): the KL enters with a
minus sign (a divergence from the demonstrations is penalized, as the text says it should keep the
robot close to them), and c is a penalty for being blocked (the paper's table gives 0.2 for an
action that completes, yet calls c a penalty and subtracts it). Privileged simulator state (the
peg's and the hole's true poses) enters here only, never the observation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from mimictouch_drake.systems.action_composer import (RESIDUAL_ROTATION_LIMIT,
                                                      RESIDUAL_TRANSLATION_LIMIT)


@dataclass
class RewardConfig:
    # Weight of the KL divergence from the demonstrations (the paper: 0.5).
    alpha: float = 0.5
    # Weight of the distance reward d (the paper: 0.3).
    beta: float = 0.3
    # Weight of the orientation reward o (the paper: 0.2).
    gamma: float = 0.2
    # Reward of a successful step, which ends the episode (the paper: 1).
    success_reward: float = 1.0
    # Added to every step that is not a success (the paper: 0). The shaped terms pay up to
    # beta + gamma = 0.5 a step near the hole, so with 0 an episode that hovers there without
    # succeeding returns more than one that succeeds (README, "Residual SAC"); -(beta + gamma)
    # makes every unsuccessful step cost, so that succeeding sooner is better.
    step_offset: float = 0.0
    # The blocking penalty c and the time the end-effector must have failed to follow, s.
    blocked_penalty: float = 0.2
    blocked_time: float = 0.5
    # The lead (m) that counts as not following, and the motion (m) that counts as not moving.
    blocked_tolerance: float = 0.002
    # The slip penalty s and the normalized tactile-embedding jump that counts as a slip.
    slip_penalty: float = 0.5
    slip_threshold: float = 0.5
    # Floor of both Gaussians' standard deviations in the KL, per action component
    # ([m, m, m, rad, rad, rad]; default: the residual's limits).
    std_floor: list[float] = None

    def __post_init__(self):
        if self.std_floor is None:
            self.std_floor = [RESIDUAL_TRANSLATION_LIMIT] * 3 + [RESIDUAL_ROTATION_LIMIT] * 3
        self.validate()

    def validate(self) -> None:
        for name in ("alpha", "beta", "gamma", "blocked_penalty", "slip_penalty"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"reward.{name}: must be finite and >= 0, got {value}")
        for name in ("blocked_time", "blocked_tolerance", "slip_threshold"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"reward.{name}: must be finite and > 0, got {value}")
        for name in ("success_reward", "step_offset"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"reward.{name}: must be finite, got {getattr(self, name)}")
        floor = np.asarray(self.std_floor, dtype=float)
        if floor.shape != (6,) or not np.all(np.isfinite(floor)) or np.any(floor <= 0):
            raise ValueError(f"reward.std_floor: expected 6 finite numbers > 0, got {self.std_floor}")


def DistanceReward(distance: float) -> float:
    """d = 1 - tanh(10 * distance), distance in metres."""
    return 1.0 - math.tanh(10.0 * float(distance))


def OrientationReward(angle: float) -> float:
    """o = 1 - tanh(7.5 * angle), angle in radians."""
    return 1.0 - math.tanh(7.5 * abs(float(angle)))


def AxisAngle(axis_a: ArrayLike, axis_b: ArrayLike) -> float:
    """The angle (rad) between two axis directions (not normalized needed)."""
    a = np.asarray(axis_a, dtype=float)
    b = np.asarray(axis_b, dtype=float)
    cos = float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))
    return math.acos(min(1.0, max(-1.0, cos)))


def Blocked(leads: ArrayLike, positions: ArrayLike, *, tolerance: float) -> bool:
    """Whether the motion is blocked over a window of policy steps: `leads` the distance (m) from
    the target to the measured end-effector position at each step of the window, `positions` the
    measured positions (n, 3) at those steps. Blocked when every lead is >= tolerance and the
    end-effector stayed within `tolerance` of where the window began."""
    leads = np.asarray(leads, dtype=float)
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    if len(leads) == 0 or len(leads) != len(positions):
        return False
    moved = float(np.max(np.linalg.norm(positions - positions[0], axis=1)))
    return bool(np.all(leads >= tolerance) and moved < tolerance)


def BlockingPenalty(blocked: bool, penalty: float = 0.2) -> float:
    """c: `penalty` when blocked, else 0."""
    return float(penalty) if blocked else 0.0


def SlipPenalty(y_T: ArrayLike, y_T_previous: ArrayLike | None, *, scale: float, threshold: float = 0.5,
                penalty: float = 0.5) -> float:
    """s: `penalty` when ||y_T - y_T_previous|| / scale >= threshold (scale: the library's
    largest pairwise tactile distance), else 0. No previous embedding (None): 0."""
    if y_T_previous is None:
        return 0.0
    jump = np.linalg.norm(np.asarray(y_T, float) - np.asarray(y_T_previous, float)) / scale
    return float(penalty) if jump >= threshold else 0.0


def NeighbourGaussian(actions: ArrayLike, distances: ArrayLike, *,
                      std_floor: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Q: (mean (6,), variance (6,)) of the k neighbours' actions (k, 6) weighted by
    softmax(-distance) as the kNN policy weighs them, the variance floored at std_floor**2."""
    actions = np.asarray(actions, dtype=float).reshape(-1, 6)
    d = np.asarray(distances, dtype=float).reshape(-1)
    w = np.exp(-(d - d.min()))
    w /= w.sum()
    mean = w @ actions
    var = w @ (actions - mean) ** 2
    return mean, np.maximum(var, np.asarray(std_floor, float) ** 2)


def GaussianKL(mean_p: ArrayLike, var_p: ArrayLike, mean_q: ArrayLike,
               var_q: ArrayLike) -> float:
    """KL(P || Q) of two Gaussians with diagonal covariances (variances given), in nats."""
    mp, vp = np.asarray(mean_p, float), np.asarray(var_p, float)
    mq, vq = np.asarray(mean_q, float), np.asarray(var_q, float)
    return float(0.5 * np.sum(np.log(vq / vp) + (vp + (mp - mq) ** 2) / vq - 1.0))


def LostGraspCharge(steps_left: int, config: RewardConfig) -> float:
    """Added to the reward of the step at which the peg left the grasp (which ends the episode):
    the step offset of every step the episode did not take, so that losing the peg costs at
    least what trying to the end would (0 with the paper's offset 0). Without it, a negative
    offset makes dropping the peg early the cheapest way out: measured, a residual on Default
    that had reached 11/25 learned to drop the peg within 30-50 steps and fell to 0/25
    (docs/residual.md)."""
    return float(config.step_offset) * max(0, int(steps_left))


def Reward(*, success: bool, kl: float, d: float, o: float, c: float, s: float,
           config: RewardConfig) -> float:
    """R: success_reward on success, else -alpha KL + beta d + gamma o - c - s + step_offset."""
    if success:
        return float(config.success_reward)
    return float(-config.alpha * kl + config.beta * d + config.gamma * o - c - s
                 + config.step_offset)
