"""ResidualEnv: the insertion diagram as a gymnasium environment for the residual policy.

One `step` is one policy period (1/15 s). The diagram (station + controller with the frozen base
policy, the kNN policy or the scripted insertion, and a `ResidualPolicy` whose residual is the
environment's action on `residual.command`) is built once; `reset(seed)` sets the context back to
its defaults, puts the robot and the peg at the start pose the scenario's randomization draws with
`seed` (as a rollout with that seed starts: `InsertionEpisode.Reset`) and re-initializes the
simulator.

Step j: the command u_j in [-1, 1]^6 is held as the residual a_r,j = u_j * limits for one period,
during which the controller applies, at the next tick, a_o,j + a_r,j; the episode is judged
(`success.EvaluateInsertion`) at the end of the period, then the tick's events run and the next
observation is what the ResidualPolicy stored at that tick. The episode ends at success, when the
peg leaves the grasp (terminated) or after `controller.max_actions` steps (truncated), as
`InsertionEpisode.run` judges a rollout.

The reward (`policies.residual.reward`) may use the simulator's ground truth; the observation
never does.
"""

from __future__ import annotations

import math
import time
from collections import deque
from typing import TYPE_CHECKING

import gymnasium
import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike

from mimictouch_drake.actions import ACTION_SIZE
from mimictouch_drake.policies.residual.actor import RESIDUAL_LIMITS, ScaleResidual
from mimictouch_drake.policies.residual.observation import ObservationNormalizer
from mimictouch_drake.policies.residual.reward import (AxisAngle, Blocked, BlockingPenalty,
                                                       DistanceReward, GaussianKL, LostGraspCharge,
                                                       NeighbourGaussian, OrientationReward, Reward,
                                                       RewardConfig, SlipPenalty)
from mimictouch_drake.policies.residual.system import (COMMAND_PORT, MakeResidualWithEncoders,
                                                       ResidualPolicy)
from mimictouch_drake.scenario import Scenario

if TYPE_CHECKING:
    from mimictouch_drake.learning.encoders import Encoders
    from mimictouch_drake.policies.knn.library import DemoLibrary


class ResidualEnv(gymnasium.Env):
    """See the module docstring. `library` None: the scripted insertion is the base policy (then
    the KL term is 0: there are no demonstrations to compare with)."""

    metadata = {"render_modes": []}

    def __init__(self, scenario: Scenario, *, encoders: Encoders,
                 normalizer: ObservationNormalizer, library: DemoLibrary | None = None,
                 reward: RewardConfig | None = None):
        from mimictouch_drake.policies.knn.system import MakeKnnPolicy
        from mimictouch_drake.simulation import InsertionEpisode

        super().__init__()
        scenario.validate()
        self.scenario = scenario
        self.library = library
        self.normalizer = normalizer
        self.reward_config = reward if reward is not None else RewardConfig()
        rate = scenario.controller.policy_rate
        self._residual = ResidualPolicy(normalizer=normalizer, actor=None, rate=rate)
        if library is not None:
            policy = MakeKnnPolicy(library, encoders, rate=rate)
            residual = self._residual
        else:
            policy = None
            residual = MakeResidualWithEncoders(self._residual, encoders)
        self.episode = InsertionEpisode(scenario, policy=policy, residual=residual)
        self.diagram = self.episode.diagram
        self.simulator = self.episode.simulator
        self.plant = self.episode.plant
        controller = self.diagram.GetSubsystemByName("controller")
        self._policy = controller.GetSubsystemByName("policy")
        self._integrator = controller.GetSubsystemByName("pose_target_integrator")
        self._station = self.diagram.GetSubsystemByName("station")
        self._command = self.diagram.GetInputPort(COMMAND_PORT)
        self._period = 1.0 / rate
        self._window = max(1, math.ceil(self.reward_config.blocked_time * rate - 1e-9))
        from mimictouch_drake.world import FixturePose

        X_WF = FixturePose(scenario.fixture)
        self._hole_axis = np.array(X_WF.rotation().matrix()[:, 2])
        self._target = X_WF @ np.array([0.0, 0.0, -scenario.fixture.success_depth])
        self._peg = self.plant.GetBodyByName("peg")
        self._frame_B = self.plant.GetFrameByName("peg_bottom")
        self.observation_space = spaces.Box(-np.inf, np.inf, (normalizer.size,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (ACTION_SIZE,), np.float32)
        self._policy_std = None
        self.last_reset_time_s = 0.0
        self._steps = 0

    # Contexts --------------------------------------------------------------------------------

    def _ctx(self, system):
        return system.GetMyContextFromRoot(self.simulator.get_context())

    def _observation(self) -> np.ndarray:
        return np.asarray(self._residual.GetOutputPort("observation").Eval(
            self._ctx(self._residual)), dtype=np.float32)

    def set_policy_std(self, std_u: ArrayLike | None) -> None:
        """The standard deviation (in [-1, 1] units, per component) of the distribution the next
        action is drawn from (SAC's Gaussian, mapped through tanh); None: a deterministic action
        (the KL's P then has the floor's width)."""
        self._policy_std = None if std_u is None else np.asarray(std_u, dtype=float)

    # gymnasium ---------------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None,
              options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        start_seed = int(seed) if seed is not None else int(self.np_random.integers(0, 2**31 - 1))
        t0 = time.perf_counter()
        self.episode.Reset(start_seed)
        self._command.FixValue(self.simulator.get_mutable_context(), np.zeros(ACTION_SIZE))
        self.simulator.Initialize()
        self.simulator.AdvancePendingEvents()  # the tick at t = 0: the first observation
        self.last_reset_time_s = time.perf_counter() - t0
        self._steps = 0
        self._leads = deque(maxlen=self._window)
        self._positions = deque(maxlen=self._window)
        self._start_seed = start_seed
        self._policy_std = None
        return self._observation(), {"start_seed": start_seed, "reset_time_s": self.last_reset_time_s}

    def _kl(self, stored, a_o, a_r) -> float:
        if self.library is None:
            return 0.0
        floor = np.asarray(self.reward_config.std_floor, dtype=float)
        q = self.library.query_keys(stored["y_T"], stored["y_A"], stored["X_WE"])
        indices, distances = self.library.neighbours(q)
        mean_q, var_q = NeighbourGaussian(self.library.actions[indices], distances,
                                          std_floor=floor)
        std_p = floor if self._policy_std is None else np.maximum(
            self._policy_std * RESIDUAL_LIMITS, floor)
        return GaussianKL(a_o + a_r, std_p ** 2, mean_q, var_q)

    def step(self, action: ArrayLike) -> tuple[np.ndarray, float, bool, bool, dict]:
        u = np.clip(np.asarray(action, dtype=float).reshape(ACTION_SIZE), -1.0, 1.0)
        context = self.simulator.get_mutable_context()
        stored = self._residual.Stored(self._ctx(self._residual))
        a_o = np.array(self._policy.GetOutputPort("action").Eval(self._ctx(self._policy)))
        a_r = ScaleResidual(u)
        kl = self._kl(stored, a_o, a_r)
        self._command.FixValue(context, u)
        self._steps += 1
        self.simulator.AdvanceTo(self._steps * self._period)  # one tick a step (no drift)
        outcome = self.episode.outcome()
        plant_context = self.plant.GetMyContextFromRoot(context)
        p_WB = self._frame_B.CalcPoseInWorld(plant_context).translation()
        peg_axis = np.array(self._peg.EvalPoseInWorld(plant_context).rotation().matrix()[:, 2])
        d = DistanceReward(np.linalg.norm(p_WB - self._target))
        o = OrientationReward(AxisAngle(peg_axis, self._hole_axis))
        p_desired = self._integrator.GetOutputPort("X_WE_desired").Eval(
            self._ctx(self._integrator)).translation()
        p_measured = self._station.GetOutputPort("ee.X_WE").Eval(
            self._ctx(self._station)).translation()
        self._leads.append(float(np.linalg.norm(p_desired - p_measured)))
        self._positions.append(p_measured)
        rc = self.reward_config
        blocked = len(self._leads) == self._window and Blocked(
            self._leads, self._positions, tolerance=rc.blocked_tolerance)
        c = BlockingPenalty(blocked, rc.blocked_penalty)
        self.simulator.AdvancePendingEvents()  # the next tick: the next observation
        y_T_new = self._residual.Stored(self._ctx(self._residual))["y_T"]
        s = SlipPenalty(y_T_new, stored["y_T"], scale=self.normalizer.tactile_scale,
                        threshold=rc.slip_threshold, penalty=rc.slip_penalty)
        reward = Reward(success=outcome.success, kl=kl, d=d, o=o, c=c, s=s, config=rc)
        lost_grasp = bool(not outcome.success and not outcome.in_grasp)
        if lost_grasp:
            reward += LostGraspCharge(self.scenario.controller.max_actions - self._steps, rc)
        terminated = bool(outcome.success or lost_grasp)
        truncated = bool(not terminated and self._steps >= self.scenario.controller.max_actions)
        self._policy_std = None
        info = {"success": outcome.success, "in_grasp": outcome.in_grasp,
                "peg_depth_m": outcome.peg_depth_m, "lateral_offset_m": outcome.lateral_offset_m,
                "actions": outcome.actions, "a_o": a_o, "a_r": a_r, "kl": kl, "d": d, "o": o,
                "c": c, "s": s, "blocked": bool(blocked), "lost_grasp": lost_grasp}
        return self._observation(), reward, terminated, truncated, info
