"""Residual SAC training: the paper's Algorithm 1 with Stable-Baselines3's SAC.

Schedule (the paper's section 4.3): the replay buffer starts with `seed_episodes` episodes of the
frozen base policy alone (the zero residual); then each iteration runs `episodes_per_iteration`
new episodes from randomized starts in the worker processes (`rl.collect`) and makes
`updates_per_step` SAC updates per new transition in this process, each on a batch drawn half from
the new episodes and half from the rest of the buffer (the paper's five new and five replayed
trajectories). The actor's last layer starts at zero, so the first iteration's mean residual is
zero; its exploration starts from `initial_std`.

After every iteration, written atomically into `out`:
  checkpoint.pt      everything to resume: SAC's networks and optimizers, the entropy
                     coefficient, RNG states, counters, the curve, the settings; the replay buffer
                     is in `buffer/` (one file per iteration, written once)
  residual.pt        what inference needs (`LoadResidual`): the actor, the normalization, the
                     base; the actor of the best evaluation so far (the fresh, zero residual
                     until one beats it; ties keep the earlier), so the held-out seeds of the
                     curve are a validation set: report success on other seeds
  residual_last.pt   the same for the actor of the last iteration
  learning_curve.csv success on the fixed held-out seeds every `eval_every` episodes, with 95%
  learning_curve.png Wilson intervals, against episodes and wall-clock hours, the base alone as a line

Running again with the same `out` resumes after the last iteration; a checkpoint made with another
library, other encoders, scenario or settings is refused, naming what differs.
"""

from __future__ import annotations

import copy
import csv
import io
import math
import random
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from mimictouch_drake.backends.backend import CheckProcesses
from mimictouch_drake.statistics import WilsonInterval
from mimictouch_drake.files import ConfigDifferences, SaveTorchAtomically, WriteAtomically

if TYPE_CHECKING:
    from mimictouch_drake.backends.backend import Backend
    from mimictouch_drake.policies.residual.observation import ObservationNormalizer
    from mimictouch_drake.scenario import Scenario

from mimictouch_drake.policies.residual.file import FileSha256, LoadResidual, SaveResidual  # noqa: F401

CHECKPOINT_FORMAT = "mimictouch-residual-sac-checkpoint"
SCHEMA_VERSION = 1
CURVE_FIELDS = ("episodes", "env_steps", "wall_time_s", "wall_hours", "successes", "n",
                "success_rate", "ci_low", "ci_high", "knn_success_rate")


@dataclass
class TrainingConfig:
    # New episodes per iteration (the paper: 5).
    episodes_per_iteration: int = 5
    # Episodes of the base policy alone that seed the replay buffer.
    seed_episodes: int = 5
    # SAC updates per new environment step.
    updates_per_step: float = 1.0
    # SAC minibatch size (half new transitions, half replayed).
    batch_size: int = 256
    learning_rate: float = 3e-4
    # The actor's learning rate (None: learning_rate); the critics and the entropy coefficient
    # keep learning_rate.
    actor_learning_rate: float | None = None
    gamma: float = 0.99
    tau: float = 0.005
    # Entropy coefficient: "auto" (learned), "auto_<initial>" or a number.
    ent_coef: str = "auto_0.1"
    # Hidden layers of the actor and the critics.
    hidden: list[int] = field(default_factory=lambda: [256, 256])
    # The exploration's initial standard deviation before tanh (the log-std layer's bias).
    initial_std: float = 0.5
    # SAC updates that train the critics only (the actor and the entropy coefficient stay as
    # they are), as residual policy learning's burn-in: the fresh critics' random slope in the
    # action otherwise drags the actor's mean off in one direction (measured: +0.3 to +0.5 in roll
    # and yaw after the first iteration on Shift).
    critic_burn_in_updates: int = 1000
    # Replay buffer capacity in transitions.
    buffer_size: int = 100_000
    # Held-out evaluation: this many seeds from eval_seed_start, every eval_every new episodes.
    eval_episodes: int = 10
    eval_seed_start: int = 100_000
    eval_every: int = 20
    # Seed of SAC's initialization and sampling and of the episodes' start and noise seeds.
    seed: int = 0
    # The actor's pull toward the zero residual (the base policy's own action): this weight times
    # the mean squared squashed mean action is added to the actor's loss, in the critics' units
    # (returns); 0: SAC's own actor loss.
    residual_pull: float = 0.0
    # Each embedding observed as its first M whitened principal components over the library (or
    # the base's calibration rollout); None: the full normalized embeddings (observation.py).
    embedding_components: int | None = None
    # The training episodes' exploration noise: its spectral exponent (power ~ 1 / f^exponent,
    # `rl.noise`), 0 SAC's white noise, 1 pink: a correction held for a while gets tried.
    exploration_noise_exponent: float = 0.0

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        for name in ("episodes_per_iteration", "batch_size", "buffer_size", "eval_episodes",
                     "eval_every"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"training.{name}: must be >= 1, got {getattr(self, name)}")
        if self.critic_burn_in_updates < 0:
            raise ValueError("training.critic_burn_in_updates: must be >= 0, got "
                             f"{self.critic_burn_in_updates}")
        if self.seed_episodes < 0 or self.seed < 0 or self.eval_seed_start < 0:
            raise ValueError("training.seed_episodes, seed, eval_seed_start: must be >= 0")
        if not (self.updates_per_step >= 0 and math.isfinite(self.updates_per_step)):
            raise ValueError(f"training.updates_per_step: must be >= 0, got {self.updates_per_step}")
        if not (math.isfinite(self.residual_pull) and self.residual_pull >= 0):
            raise ValueError(f"training.residual_pull: must be >= 0, got {self.residual_pull}")
        for name in ("learning_rate", "tau", "initial_std"):
            if not getattr(self, name) > 0:
                raise ValueError(f"training.{name}: must be > 0, got {getattr(self, name)}")
        if self.actor_learning_rate is not None and not self.actor_learning_rate > 0:
            raise ValueError("training.actor_learning_rate: must be > 0 or None, got "
                             f"{self.actor_learning_rate}")
        if not 0 < self.gamma <= 1:
            raise ValueError(f"training.gamma: must be in (0, 1], got {self.gamma}")
        if self.embedding_components is not None and (
                isinstance(self.embedding_components, bool) or self.embedding_components < 1):
            raise ValueError("training.embedding_components: must be >= 1 or None, got "
                             f"{self.embedding_components}")
        if not (math.isfinite(self.exploration_noise_exponent)
                and 0 <= self.exploration_noise_exponent <= 2):
            raise ValueError("training.exploration_noise_exponent: must be in [0, 2], got "
                             f"{self.exploration_noise_exponent}")
        if not self.hidden or min(self.hidden) < 1:
            raise ValueError(f"training.hidden: expected layer sizes >= 1, got {self.hidden}")

    def training_start_seed(self, episode: int) -> int:
        return 1_000_000 * (self.seed + 1) + int(episode)


# The replay buffer --------------------------------------------------------------------------------

def _recent_half_buffer_class():
    from stable_baselines3.common.buffers import ReplayBuffer

    class RecentHalfReplayBuffer(ReplayBuffer):
        """SB3's ReplayBuffer; a batch is half from the transitions since `recent_start` (this
        iteration's episodes) and half from those before it (uniform when either is empty)."""

        recent_start = 0

        def sample(self, batch_size, env=None):
            start, pos = int(self.recent_start), int(self.pos)
            if self.full or not 0 < start < pos:
                return super().sample(batch_size, env=env)
            new = batch_size // 2
            inds = np.concatenate([np.random.randint(start, pos, size=new),
                                   np.random.randint(0, start, size=batch_size - new)])
            return self._get_samples(inds, env=env)

    return RecentHalfReplayBuffer


def _add_episode(buffer, episode: dict) -> int:
    obs, actions, rewards = episode["observations"], episode["actions"], episode["rewards"]
    T = len(actions)
    for t in range(T):
        last = t == T - 1
        done = last and (episode["terminated"] or episode["truncated"])
        timeout = last and episode["truncated"] and not episode["terminated"]
        buffer.add(obs[t][None], obs[t + 1][None], actions[t][None], np.array([rewards[t]]),
                   np.array([done]), [{"TimeLimit.truncated": timeout}])
    return T


# Training ------------------------------------------------------------------------------------------

@dataclass
class TrainingResult:
    episodes: int
    env_steps: int
    wall_time_s: float
    success_rate: float
    ci_low: float
    ci_high: float
    knn_success_rate: float
    out_dir: str
    iterations: int = 0
    resumed: bool = False
    # residual.pt's actor: after this many training episodes, with this held-out success.
    selected_episodes: int = 0
    selected_success_rate: float = 0.0

    def summary(self) -> dict:
        return {k: getattr(self, k) for k in ("episodes", "env_steps", "wall_time_s",
                                              "success_rate", "ci_low", "ci_high",
                                              "knn_success_rate", "selected_episodes",
                                              "selected_success_rate", "out_dir")}


def _dummy_env(obs_size: int):
    import gymnasium
    from gymnasium import spaces

    class Spaces(gymnasium.Env):  # SB3 wants an env for the spaces; episodes run in the workers
        observation_space = spaces.Box(-np.inf, np.inf, (obs_size,), np.float32)
        action_space = spaces.Box(-1.0, 1.0, (6,), np.float32)

        def reset(self, *, seed=None, options=None):
            return np.zeros(obs_size, np.float32), {}

        def step(self, action):
            return np.zeros(obs_size, np.float32), 0.0, True, False, {}

    return Spaces()


def _make_sac(config: TrainingConfig, obs_size: int, device: str):
    from stable_baselines3 import SAC
    from stable_baselines3.common.logger import Logger

    actor_lr = config.actor_learning_rate

    class ResidualSAC(SAC):
        """SB3's SAC, the actor's optimizer at its own learning rate."""

        def _update_learning_rate(self, optimizers):
            super()._update_learning_rate(optimizers)
            if actor_lr is not None:
                for group in self.actor.optimizer.param_groups:
                    group["lr"] = actor_lr

    model = ResidualSAC("MlpPolicy", _dummy_env(obs_size), learning_rate=config.learning_rate,
                buffer_size=config.buffer_size, learning_starts=0, batch_size=config.batch_size,
                tau=config.tau, gamma=config.gamma, ent_coef=config.ent_coef,
                replay_buffer_class=_recent_half_buffer_class(),
                policy_kwargs={"net_arch": list(config.hidden)}, seed=config.seed, device=device)
    model.set_logger(Logger(folder=None, output_formats=[]))  # (configure() makes a /tmp folder)
    with torch.no_grad():  # the fresh residual is exactly zero; exploration from initial_std
        model.actor.mu.weight.zero_()
        model.actor.mu.bias.zero_()
        model.actor.log_std.weight.zero_()
        model.actor.log_std.bias.fill_(math.log(config.initial_std))
    if config.residual_pull > 0:
        PullTowardTheBase(model.actor, config.residual_pull)
    return model


def PullTowardTheBase(actor: torch.nn.Module, weight: float) -> None:
    """Adds weight * mean(tanh(mean action)^2), over the batch and the six components, to the
    loss of every backward pass through the actor's mean layer: a gradient on that layer's
    output, added where it is computed with gradients. In SAC's update that is the actor's loss
    alone (the entropy coefficient's loss detaches the log-probability, the critics' targets run
    without gradients), so the deterministic residual is pulled toward zero, the base policy's
    action, unless the critics' slope in the action outweighs the pull."""
    def on_forward(module, inputs, output):
        if output.requires_grad:
            def pulled(grad):
                t = torch.tanh(output.detach())
                return grad + weight * 2.0 * t * (1.0 - t * t) / output.numel()

            output.register_hook(pulled)

    actor.mu.register_forward_hook(on_forward)


def _TrainCriticsOnly(model, updates: int, batch_size: int) -> None:
    """`updates` SAC updates of the critics alone: the actor's and the entropy coefficient's
    weights and optimizer states are put back after SB3's update."""
    kept = (copy.deepcopy(model.actor.state_dict()),
            copy.deepcopy(model.actor.optimizer.state_dict()),
            model.log_ent_coef.detach().clone(),
            copy.deepcopy(model.ent_coef_optimizer.state_dict())
            if model.ent_coef_optimizer is not None else None)
    model.train(gradient_steps=updates, batch_size=batch_size)
    model.actor.load_state_dict(kept[0])
    model.actor.optimizer.load_state_dict(kept[1])
    with torch.no_grad():
        model.log_ent_coef.copy_(kept[2])
    if kept[3] is not None:
        model.ent_coef_optimizer.load_state_dict(kept[3])


def ResolveDevice(device: str) -> str:
    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device not in ("cpu", "cuda"):
        raise ValueError(f"device: expected cpu, cuda or auto, got {device!r}")
    if device == "cuda" and not torch.cuda.is_available():
        raise ValueError("device: cuda asked for, but torch sees no CUDA device")
    return device


def CalibrateNormalizer(scenario: Scenario, encoders: str, *, seed: int = 0,
                        components: int | None = None) -> ObservationNormalizer:
    """The normalization for a base without a library: from one rollout of the base alone
    (ObservationNormalizer.from_samples of what the residual observed)."""
    from pydrake.common.yaml import yaml_dump_typed

    from mimictouch_drake.policies.factory import LoadEncoders
    from mimictouch_drake.policies.residual.observation import ObservationNormalizer
    from mimictouch_drake.backends.backend import KeepRandomState
    from mimictouch_drake.rl.collect import EnvSpec, MakeEnv

    e = LoadEncoders(encoders)
    unit = ObservationNormalizer(tactile_center=np.zeros(e.tactile_dim), tactile_scale=1.0,
                                 audio_center=np.zeros(e.audio_dim), audio_scale=1.0,
                                 R_ref=np.eye(3), pose_center=np.zeros(6), pose_divisor=np.ones(6))
    with KeepRandomState():
        env = MakeEnv(EnvSpec(scenario_yaml=yaml_dump_typed(scenario), encoders=encoders,
                              library=None, normalizer=unit.to_dict(), reward={}))
    env.reset(seed=seed)
    samples = []
    done = False
    while not done:
        stored = env._residual.Stored(env._ctx(env._residual))
        samples.append(stored)
        _, _, terminated, truncated, _ = env.step(np.zeros(6))
        done = terminated or truncated
    return ObservationNormalizer.from_samples([s["y_T"] for s in samples],
                                              [s["y_A"] for s in samples],
                                              [s["X_WE"] for s in samples],
                                              components=components)


def _write_curve(out: Path, rows: list[dict]) -> None:
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=list(CURVE_FIELDS))
    writer.writeheader()
    for r in rows:
        writer.writerow({k: r[k] for k in CURVE_FIELDS})
    WriteAtomically(out / "learning_curve.csv", text.getvalue().encode())
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, key, label in ((axes[0], "episodes", "training episodes"),
                           (axes[1], "wall_hours", "wall-clock hours")):
        x = [r[key] for r in rows]
        y = [r["success_rate"] for r in rows]
        err = [[r["success_rate"] - r["ci_low"] for r in rows],
               [r["ci_high"] - r["success_rate"] for r in rows]]
        ax.errorbar(x, y, yerr=err, marker="o", capsize=3, label="base + residual")
        if rows:
            ax.axhline(rows[0]["knn_success_rate"], color="gray", linestyle="--",
                       label="base alone")
        ax.set_xlabel(label)
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(f"success on {rows[0]['n'] if rows else 0} held-out seeds (95% Wilson)")
    axes[0].legend(loc="lower right")
    fig.tight_layout()
    png = io.BytesIO()
    fig.savefig(png, format="png", dpi=100)
    plt.close(fig)
    WriteAtomically(out / "learning_curve.png", png.getvalue())


def _settings(*, scenario_yaml: str, library: str | None, encoders_identity: str,
              config: TrainingConfig, reward: dict) -> dict:
    c = asdict(config)
    return {"library_sha256": FileSha256(library) if library else None,
            "encoders": encoders_identity, "scenario": scenario_yaml,
            "base": "knn" if library else "scripted", "reward": reward,
            **{f"training.{k}": v for k, v in c.items()}}


def _check_settings(path: Path, saved: dict, now: dict) -> None:
    """A training setting added after the checkpoint was written counts as its default there."""
    defaults = {f"training.{k}": v for k, v in asdict(TrainingConfig()).items()}
    saved = {**{k: v for k, v in defaults.items() if k not in saved}, **saved}
    diffs = ConfigDifferences(saved, now)
    if diffs:
        raise ValueError(f"{path}: made with other settings ({'; '.join(diffs)}); use another "
                         "--out or the same settings")


def _rng_state() -> dict:
    return {"torch": torch.get_rng_state(), "numpy": np.random.get_state(),
            "python": random.getstate()}


def _set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])


def _save_buffer_chunk(out: Path, index: int, episodes: list[dict]) -> str:
    name = f"buffer/iteration_{index:05d}.npz"
    data = io.BytesIO()
    arrays = {}
    for i, e in enumerate(episodes):
        for k in ("observations", "actions", "rewards"):
            arrays[f"{i}_{k}"] = e[k]
        arrays[f"{i}_flags"] = np.array([e["terminated"], e["truncated"]])
    np.savez(data, count=np.array(len(episodes)), **arrays)
    WriteAtomically(out / name, data.getvalue())
    return name


def _load_buffer_chunk(path: Path) -> list[dict]:
    with np.load(path) as z:
        n = int(z["count"])
        return [{"observations": z[f"{i}_observations"], "actions": z[f"{i}_actions"],
                 "rewards": z[f"{i}_rewards"], "terminated": bool(z[f"{i}_flags"][0]),
                 "truncated": bool(z[f"{i}_flags"][1])} for i in range(n)]


def TrainResidual(scenario: Scenario, *, encoders: str, out: str | Path, library: str | None = None,
                  scenario_name: str = "", episodes: int | None = None,
                  hours: float | None = None, config: TrainingConfig | None = None,
                  reward: dict | None = None, processes: int | None = None,
                  device: str = "cpu", threads: int = 1,
                  progress: bool = True, backend: Backend | None = None) -> TrainingResult:
    """Trains (or resumes training) a residual policy on `scenario` over the kNN policy of
    `library` (None: the scripted insertion) until `episodes` training episodes or `hours` of
    wall time (at least one of them), writing into `out` (see the module docstring).

    `threads`: torch's threads for the SAC updates on the CPU. 1 by default: on this 2-core
    machine, loaded by other work, an update took 48 ms at one thread and 827 ms at two (OpenMP's
    threads wait for each other when one of them is not scheduled).

    `backend`: where the episodes run (default: `processes` worker processes here, one per core;
    a `RayBackend` runs them on Ray actors); the SAC updates stay in this process, on `device`."""
    from mimictouch_drake.policies.residual.reward import RewardConfig

    config = config if config is not None else TrainingConfig()
    config.validate()
    reward = dict(reward or {})
    reward_config = RewardConfig(**reward)  # validates
    reward = asdict(reward_config)
    if episodes is None and hours is None:
        raise ValueError("budget: give --episodes or --hours (or both)")
    if episodes is not None and episodes < 1:
        raise ValueError(f"episodes: must be >= 1, got {episodes}")
    if hours is not None and not hours > 0:
        raise ValueError(f"hours: must be > 0, got {hours}")
    if library is not None and not Path(library).is_file():
        raise ValueError(f"library: {library} does not exist")
    device = ResolveDevice(device)
    if threads < 1:
        raise ValueError(f"threads: must be >= 1, got {threads}")
    previous = torch.get_num_threads()
    torch.set_num_threads(int(threads))
    try:
        return _Train(scenario, encoders=encoders, out=out, library=library,
                      scenario_name=scenario_name, episodes=episodes, hours=hours, config=config,
                      reward=reward, processes=processes, device=device, progress=progress,
                      backend=backend)
    finally:
        torch.set_num_threads(previous)


def _Train(scenario: Scenario, *, encoders: str, out: str | Path, library: str | None,
           scenario_name: str, episodes: int | None, hours: float | None,
           config: TrainingConfig, reward: dict, processes: int | None, device: str,
           progress: bool, backend: Backend | None = None) -> TrainingResult:
    from tqdm import tqdm

    from mimictouch_drake.policies.factory import LoadEncoders
    from mimictouch_drake.policies.knn.library import DemoLibrary
    from mimictouch_drake.policies.residual.actor import ResidualActor
    from mimictouch_drake.policies.residual.observation import ObservationNormalizer
    from mimictouch_drake.rl.collect import ActorParameters, EnvSpec, EpisodeWorkers
    from mimictouch_drake.scenario import ScenarioYaml

    if backend is None:
        from mimictouch_drake.backends.local import LocalBackend

        backend = LocalBackend()
    CheckProcesses(processes)
    scenario.validate()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    scenario_yaml = ScenarioYaml(scenario)  # as checkpoints from before new fields hold it
    enc = LoadEncoders(encoders)
    settings = _settings(scenario_yaml=scenario_yaml, library=library,
                         encoders_identity=enc.identity, config=config, reward=reward)
    checkpoint_path = out / "checkpoint.pt"
    saved = None
    if checkpoint_path.exists():
        saved = torch.load(checkpoint_path, map_location="cpu", weights_only=False)
        if saved.get("format") != CHECKPOINT_FORMAT or saved.get(
                "schema_version") != SCHEMA_VERSION:
            raise ValueError(f"{checkpoint_path}: not a residual SAC checkpoint of schema "
                             f"{SCHEMA_VERSION}")
        _check_settings(checkpoint_path, saved["settings"], settings)
        normalizer = ObservationNormalizer.from_dict(saved["normalizer"])
    elif library is not None:
        normalizer = ObservationNormalizer.from_library(DemoLibrary.load(library, encoders=enc),
                                                        components=config.embedding_components)
    else:
        normalizer = CalibrateNormalizer(scenario, encoders, seed=config.seed,
                                         components=config.embedding_components)
    del enc

    model = _make_sac(config, normalizer.size, device)
    spec = EnvSpec(scenario_yaml=scenario_yaml, encoders=encoders, library=library,
                   normalizer=normalizer.to_dict(), reward=reward)
    counters = {"episodes": 0, "env_steps": 0, "iterations": 0, "wall_time_s": 0.0,
                "next_eval": 0}
    curve, chunks = [], []
    knn_rate = None
    # residual.pt's actor: the best evaluation's (strictly better than every earlier one)
    best = {"episodes": 0, "successes": -1, "actor": None}
    if saved is not None:
        model.policy.load_state_dict(saved["policy"])
        model.actor.optimizer.load_state_dict(saved["actor_optimizer"])
        model.critic.optimizer.load_state_dict(saved["critic_optimizer"])
        with torch.no_grad():
            model.log_ent_coef.copy_(saved["log_ent_coef"])
        if model.ent_coef_optimizer is not None:
            model.ent_coef_optimizer.load_state_dict(saved["ent_coef_optimizer"])
        model._n_updates = saved["n_updates"]
        counters.update(saved["counters"])
        curve, chunks, knn_rate = saved["curve"], saved["chunks"], saved["knn_success_rate"]
        best = saved["best"]
        for name in chunks:
            for e in _load_buffer_chunk(out / name):
                _add_episode(model.replay_buffer, e)
        model.replay_buffer.recent_start = saved["recent_start"]
        _set_rng_state(saved["rng"])

    def evaluate(workers) -> tuple[int, int]:
        params = ActorParameters(model.actor)
        jobs = [(params, config.eval_seed_start + i, 0, True) for i in range(config.eval_episodes)]
        results = workers.run(jobs)
        return sum(r["success"] for r in results), len(results)

    def checkpoint() -> None:
        state = {"format": CHECKPOINT_FORMAT, "schema_version": SCHEMA_VERSION,
                 "settings": settings, "normalizer": normalizer.to_dict(),
                 "policy": model.policy.state_dict(),
                 "actor_optimizer": model.actor.optimizer.state_dict(),
                 "critic_optimizer": model.critic.optimizer.state_dict(),
                 "log_ent_coef": model.log_ent_coef.detach().clone(),
                 "ent_coef_optimizer": (model.ent_coef_optimizer.state_dict()
                                        if model.ent_coef_optimizer is not None else None),
                 "n_updates": model._n_updates, "counters": dict(counters), "curve": curve,
                 "chunks": chunks, "knn_success_rate": knn_rate,
                 "recent_start": int(model.replay_buffer.recent_start), "best": best,
                 "rng": _rng_state()}
        SaveTorchAtomically(checkpoint_path, state)
        with torch.random.fork_rng(devices=[]):  # building the copy draws initial weights
            last = ResidualActor.from_sb3(model.actor).cpu()
        chosen = copy.deepcopy(last)
        chosen.load_state_dict(best["actor"])
        for name, actor in (("residual.pt", chosen), ("residual_last.pt", last)):
            SaveResidual(out / name, actor, normalizer,
                         base=settings["base"], encoders_identity=settings["encoders"],
                         library_sha256=settings["library_sha256"], scenario_name=scenario_name)
        if curve:
            _write_curve(out, curve)

    def record(successes, n):
        if successes > best["successes"]:
            with torch.random.fork_rng(devices=[]):
                actor = ResidualActor.from_sb3(model.actor).cpu()
            best.update(episodes=counters["episodes"], successes=successes,
                        actor={k: v.clone() for k, v in actor.state_dict().items()})
        low, high = WilsonInterval(successes, n)
        curve.append({"episodes": counters["episodes"], "env_steps": counters["env_steps"],
                      "wall_time_s": counters["wall_time_s"],
                      "wall_hours": counters["wall_time_s"] / 3600.0, "successes": successes,
                      "n": n, "success_rate": successes / n, "ci_low": low, "ci_high": high,
                      "knn_success_rate": knn_rate})

    def budget_left() -> bool:
        if episodes is not None and counters["episodes"] >= episodes:
            return False
        return hours is None or counters["wall_time_s"] < hours * 3600.0

    resumed = saved is not None

    def result() -> TrainingResult:
        last = curve[-1]
        return TrainingResult(episodes=counters["episodes"], env_steps=counters["env_steps"],
                              wall_time_s=counters["wall_time_s"],
                              success_rate=last["success_rate"], ci_low=last["ci_low"],
                              ci_high=last["ci_high"], knn_success_rate=knn_rate,
                              out_dir=str(out), iterations=counters["iterations"],
                              resumed=resumed, selected_episodes=best["episodes"],
                              selected_success_rate=best["successes"] / last["n"])

    if resumed and not budget_left():
        return result()  # nothing left to do: no workers to start
    bar = tqdm(total=episodes, initial=counters["episodes"], desc="train-residual",
               unit="episode", disable=not progress)
    jobs = max(config.episodes_per_iteration, config.eval_episodes)  # at once, at most
    with EpisodeWorkers(spec, backend.workers(processes, jobs), backend=backend) as workers:
        if saved is None:
            t0 = time.perf_counter()
            seeds = [(None, config.training_start_seed(-1 - i), 0, True)
                     for i in range(config.seed_episodes)]
            seeded = workers.run(seeds)
            for e in seeded:
                counters["env_steps"] += 0  # base-only episodes are not training episodes
                _add_episode(model.replay_buffer, e)
            if seeded:
                chunks.append(_save_buffer_chunk(out, 0, seeded))
            model.replay_buffer.recent_start = model.replay_buffer.pos
            successes, n = evaluate(workers)
            knn_rate = successes / n
            counters["wall_time_s"] += time.perf_counter() - t0
            record(successes, n)
            counters["next_eval"] = config.eval_every
            checkpoint()
        while budget_left():
            t0 = time.perf_counter()
            params = ActorParameters(model.actor,
                                     noise_exponent=config.exploration_noise_exponent)
            first = counters["episodes"]
            jobs = [(params, config.training_start_seed(first + i),
                     config.training_start_seed(first + i), False)
                    for i in range(config.episodes_per_iteration)]
            new = workers.run(jobs)
            model.replay_buffer.recent_start = model.replay_buffer.pos
            steps = sum(_add_episode(model.replay_buffer, e) for e in new)
            counters["iterations"] += 1
            chunks.append(_save_buffer_chunk(out, counters["iterations"], new))
            counters["episodes"] += len(new)
            counters["env_steps"] += steps
            updates = int(round(config.updates_per_step * steps))
            burn_in = min(updates, max(0, config.critic_burn_in_updates - model._n_updates))
            model.policy.set_training_mode(True)
            if burn_in > 0:
                _TrainCriticsOnly(model, burn_in, config.batch_size)
            if updates - burn_in > 0:
                model.train(gradient_steps=updates - burn_in, batch_size=config.batch_size)
            model.policy.set_training_mode(False)
            counters["wall_time_s"] += time.perf_counter() - t0
            if counters["episodes"] >= counters["next_eval"] or not budget_left():
                t0 = time.perf_counter()
                successes, n = evaluate(workers)
                counters["wall_time_s"] += time.perf_counter() - t0
                record(successes, n)
                while counters["next_eval"] <= counters["episodes"]:
                    counters["next_eval"] += config.eval_every
            checkpoint()
            bar.update(len(new))
            bar.set_postfix(success=f"{curve[-1]['success_rate']:.2f}",
                            train=f"{sum(e['success'] for e in new)}/{len(new)}")
    bar.close()
    return result()
