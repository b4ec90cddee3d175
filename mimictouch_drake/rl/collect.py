"""Episodes of the residual environment, run by the workers of an execution backend (`backends/`:
worker processes here, one per core, or Ray actors on a cluster).

Each worker builds its `ResidualEnv` once (the diagram and the simulator; on a cluster from copies
of the library and encoders sent as bytes) and then runs whole episodes for the learner: given the
actor's parameters, a start seed and a noise seed, it returns the transitions. An episode depends
only on those (the environment is reset from its defaults), so which worker runs it does not
matter: the learner gets the same data from any number of workers, on either backend.

`EnvSpec` is what a worker needs to build the environment: plain data, so it pickles.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np
import torch
from numpy.typing import ArrayLike
from torch import nn

from mimictouch_drake.backends.shipping import SpecFiles, WithFiles
from mimictouch_drake.policies.residual.actor import ResidualActor
from mimictouch_drake.rl.noise import ColoredNoise

if TYPE_CHECKING:
    from mimictouch_drake.backends.backend import Backend
    from mimictouch_drake.rl.env import ResidualEnv

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0  # Stable-Baselines3's SAC clamps log_std to these


@dataclass(frozen=True)
class EnvSpec:
    scenario_yaml: str  # the scenario, `yaml_dump_typed`
    encoders: str  # checkpoint directory or random-<profile>-<seed>
    library: str | None  # DemoLibrary file; None: the scripted insertion is the base
    normalizer: dict  # ObservationNormalizer.to_dict()
    reward: dict  # RewardConfig fields


class StochasticActor(ResidualActor):
    """ResidualActor with SAC's state-dependent log std: u = tanh(mu + std * eps)."""

    def __init__(self, *, obs_size: int, hidden: tuple[int, ...] = (256, 256)):
        super().__init__(obs_size=obs_size, hidden=hidden)
        self.log_std = nn.Linear(self.hidden[-1], self.mu.out_features)

    def sample(self, obs: ArrayLike, generator: torch.Generator,
               eps: ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(u (6,), std of u (6,) by the delta method) for one observation; `eps` the standard
        normal noise of this step (None: drawn from `generator`, white)."""
        with torch.no_grad():
            latent = self.latent_pi(torch.as_tensor(np.asarray(obs, np.float32)[None]))
            mean = self.mu(latent)[0].double()
            std = torch.exp(torch.clamp(self.log_std(latent)[0], LOG_STD_MIN, LOG_STD_MAX)).double()
            eps = (torch.randn(mean.shape, generator=generator, dtype=torch.float64)
                   if eps is None else torch.as_tensor(np.asarray(eps, np.float64)))
            u = torch.tanh(mean + std * eps)
            std_u = std * (1.0 - torch.tanh(mean) ** 2)
        return u.numpy(), std_u.numpy()


def ActorParameters(sb3_actor: nn.Module, *, noise_exponent: float = 0.0) -> dict:
    """What a worker needs of a Stable-Baselines3 SAC actor: sizes, numpy weights and the
    spectral exponent of its exploration noise (0: SAC's white noise; `rl.noise`)."""
    linears = [m for m in sb3_actor.latent_pi if isinstance(m, nn.Linear)]
    state = {}
    for prefix, module in (("latent_pi.", sb3_actor.latent_pi), ("mu.", sb3_actor.mu),
                           ("log_std.", sb3_actor.log_std)):
        for k, v in module.state_dict().items():
            state[prefix + k] = v.detach().cpu().numpy().copy()
    return {"obs_size": linears[0].in_features,
            "hidden": tuple(m.out_features for m in linears), "state": state,
            "noise_exponent": float(noise_exponent)}


def _actor(params: dict) -> StochasticActor:
    with torch.random.fork_rng(devices=[]):  # the layers' initial weights leave torch's RNG be
        actor = StochasticActor(obs_size=params["obs_size"], hidden=params["hidden"])
    actor.load_state_dict({k: torch.as_tensor(v) for k, v in params["state"].items()})
    return actor.eval()


def MakeEnv(spec: EnvSpec) -> ResidualEnv:
    from pydrake.common.yaml import yaml_load_typed

    from mimictouch_drake.policies.factory import LoadEncoders
    from mimictouch_drake.policies.knn.library import DemoLibrary
    from mimictouch_drake.policies.residual.observation import ObservationNormalizer
    from mimictouch_drake.policies.residual.reward import RewardConfig
    from mimictouch_drake.rl.env import ResidualEnv
    from mimictouch_drake.scenario import Scenario

    scenario = yaml_load_typed(schema=Scenario, data=spec.scenario_yaml)
    encoders = LoadEncoders(spec.encoders)
    library = DemoLibrary.load(spec.library, encoders=encoders) if spec.library else None
    return ResidualEnv(scenario, encoders=encoders, library=library,
                       normalizer=ObservationNormalizer.from_dict(spec.normalizer),
                       reward=RewardConfig(**spec.reward))


def RunEpisode(env: ResidualEnv, params: dict | None, *, start_seed: int, noise_seed: int,
               deterministic: bool) -> dict:
    """One episode: `params` None is the zero residual (the base policy alone); deterministic
    uses the actor's mean; otherwise the exploration noise is white, or colored by the
    parameters' `noise_exponent` (one sequence per episode from `noise_seed`). Returns
    observations (T + 1, D), actions (T, 6), rewards (T,), terminated, truncated, success, the
    mean |a_r| (translation m, rotation rad) and times."""
    actor = _actor(params) if params is not None else None
    generator = torch.Generator().manual_seed(int(noise_seed))
    exponent = params.get("noise_exponent", 0.0) if params is not None else 0.0
    noise = (ColoredNoise(generator, env.scenario.controller.max_actions, 6, exponent)
             if actor is not None and not deterministic and exponent > 0 else None)
    start = time.perf_counter()
    obs, info = env.reset(seed=int(start_seed))
    observations, actions, rewards, residuals = [obs], [], [], []
    terms = {"kl": 0.0, "d": 0.0, "o": 0.0, "c": 0.0, "s": 0.0}
    terminated = truncated = False
    while not (terminated or truncated):
        if actor is None:
            u = np.zeros(6)
        elif deterministic:
            u = actor.act(obs)
        else:
            u, std_u = actor.sample(obs, generator,
                                    None if noise is None else noise[len(actions)])
            env.set_policy_std(std_u)
        obs, reward, terminated, truncated, step_info = env.step(u)
        observations.append(obs)
        actions.append(np.asarray(u, np.float32))
        rewards.append(reward)
        residuals.append(step_info["a_r"])
        for k in terms:
            terms[k] += step_info[k]
    residuals = np.asarray(residuals)
    return {"start_seed": int(start_seed), "observations": np.asarray(observations, np.float32),
            "actions": np.asarray(actions, np.float32), "rewards": np.asarray(rewards),
            "terminated": bool(terminated), "truncated": bool(truncated),
            "success": bool(step_info["success"]), "steps": len(actions),
            "residual_translation_m": float(np.mean(np.linalg.norm(residuals[:, :3], axis=1))),
            "residual_rotation_rad": float(np.mean(np.linalg.norm(residuals[:, 3:], axis=1))),
            "reward_terms": {k: v / len(actions) for k, v in terms.items()},
            "reset_time_s": info["reset_time_s"], "wall_time_s": time.perf_counter() - start}


def _env_worker(spec: EnvSpec, files: dict[str, str]) -> ResidualEnv:
    return MakeEnv(WithFiles(spec, files))


def _episode(env: ResidualEnv, job: tuple) -> dict:
    params, start_seed, noise_seed, deterministic = job
    return RunEpisode(env, params, start_seed=start_seed, noise_seed=noise_seed,
                      deterministic=deterministic)


class EpisodeWorkers:
    """`processes` workers of `backend` (default: worker processes here), each with its own
    environment; on the local backend, `processes` 1 runs the episodes here. Use as a context
    manager."""

    def __init__(self, spec: EnvSpec, processes: int, *, backend: Backend | None = None):
        if processes < 1:
            raise ValueError(f"processes: must be >= 1, got {processes}")
        if backend is None:
            from mimictouch_drake.backends.local import LocalBackend

            backend = LocalBackend()
        self.spec, self.processes, self.backend = spec, processes, backend
        self._pool = None

    def __enter__(self):
        self._pool = self.backend.pool(
            _env_worker, self.spec, files=SpecFiles(self.spec), workers=self.processes,
            describe=lambda job: f"episode from start seed {job[1]}")
        self._pool.__enter__()
        return self

    def __exit__(self, *exc):
        pool, self._pool = self._pool, None
        if pool is not None:
            pool.__exit__(*exc)
        return False

    @property
    def retries(self) -> list:
        """The episodes run again after their worker died (backends.backend.Retry each)."""
        return self._pool.retries if self._pool is not None else []

    @property
    def timings(self) -> dict[int, tuple[float, float]]:
        """Of the last `run`: job index -> (seconds in the worker, seconds to its result)."""
        return self._pool.timings if self._pool is not None else {}

    def run(self, jobs: Iterable[tuple]) -> list[dict]:
        """jobs: (params, start_seed, noise_seed, deterministic) each; results in job order."""
        if self._pool is None:
            raise RuntimeError("EpisodeWorkers: use it as a context manager (with ... as workers)")
        self._pool.timings.clear()
        return self._pool.map(_episode, list(jobs))


def spec_dict(spec: EnvSpec) -> dict:
    return asdict(spec)
