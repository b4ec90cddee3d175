"""Speed of residual SAC's pieces (mimictouch_drake/rl).

    python benchmarks/rl_speed.py [--json] [--episodes N] [--processes P] [--updates U]
                                  [--library FILE --encoders SPEC] [--scenario_name NAME]
                                  [--max_actions M] [--device cpu|cuda]

Prints:
* the environment's reset time (context back to defaults, the start pose's IK, re-initialization
  and the first tick), mean and max over the resets of the episodes below;
* episodes per wall hour: N episodes of the residual environment (zero residual, SAC's
  exploration noise would cost nothing more) in P worker processes, as training collects them,
  counting each worker's start-up once (given separately), and the mean environment step time;
* the SAC update time per environment step: U Stable-Baselines3 SAC updates (batch 256) on a
  replay buffer of random transitions of the observation's size, divided by U (one update per
  new step is the training's default).

Without --library the base is the scripted insertion and the residual observes random cpu-profile
encoders' embeddings (`random-cpu-0`); with it, the kNN policy of that library.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import time

import numpy as np
import pydrake.common  # noqa: F401
from pydrake.common.yaml import yaml_dump_typed

from mimictouch_drake import INSERTION_SCENARIOS
from mimictouch_drake.scenario import LoadScenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=4)
    parser.add_argument("--processes", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--updates", type=int, default=200)
    parser.add_argument("--library")
    parser.add_argument("--encoders", default="random-cpu-0")
    parser.add_argument("--scenario_name", default="Default")
    parser.add_argument("--max_actions", type=int, default=100)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=1, help="torch threads of the updates")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    logging.getLogger("drake").setLevel(logging.ERROR)

    import torch

    from mimictouch_drake.policies.factory import LoadEncoders
    from mimictouch_drake.policies.knn.library import DemoLibrary
    from mimictouch_drake.policies.residual.observation import ObservationNormalizer
    from mimictouch_drake.rl.collect import EnvSpec, EpisodeWorkers
    from mimictouch_drake.rl.training import CalibrateNormalizer, TrainingConfig, _make_sac

    scenario = LoadScenario(filename=INSERTION_SCENARIOS, scenario_name=args.scenario_name,
                            scenario_text="{controller: {max_actions: %d}}" % args.max_actions)
    if args.library:
        normalizer = ObservationNormalizer.from_library(
            DemoLibrary.load(args.library, encoders=LoadEncoders(args.encoders)))
    else:
        normalizer = CalibrateNormalizer(scenario, args.encoders)
    spec = EnvSpec(scenario_yaml=yaml_dump_typed(scenario), encoders=args.encoders,
                   library=args.library, normalizer=normalizer.to_dict(), reward={})
    t0 = time.perf_counter()
    with EpisodeWorkers(spec, args.processes) as workers:
        workers.run([(None, 10_000 + i, 0, True) for i in range(args.processes)])  # start-up
        startup = time.perf_counter() - t0
        t0 = time.perf_counter()
        results = workers.run([(None, 20_000 + i, 0, True) for i in range(args.episodes)])
        wall = time.perf_counter() - t0
    steps = sum(r["steps"] for r in results)
    resets = [r["reset_time_s"] for r in results]
    step_time = np.mean([(r["wall_time_s"] - r["reset_time_s"]) / r["steps"] for r in results])

    torch.set_num_threads(args.threads)
    model = _make_sac(TrainingConfig(), normalizer.size, args.device)
    rng = np.random.default_rng(0)
    for _ in range(2_000):
        obs = rng.normal(size=(1, normalizer.size)).astype(np.float32)
        model.replay_buffer.add(obs, obs, rng.uniform(-1, 1, (1, 6)).astype(np.float32),
                                np.array([0.1]), np.array([False]), [{}])
    model.train(gradient_steps=5, batch_size=256)  # warm-up
    t0 = time.perf_counter()
    model.train(gradient_steps=args.updates, batch_size=256)
    update = (time.perf_counter() - t0) / args.updates

    figures = {"base": "knn" if args.library else "scripted", "scenario": args.scenario_name,
               "processes": args.processes, "episodes": args.episodes, "env_steps": steps,
               "episodes_per_hour": 3600.0 * args.episodes / wall,
               "env_steps_per_s": steps / wall, "step_time_s": float(step_time),
               "reset_time_s": float(np.mean(resets)), "reset_time_max_s": float(np.max(resets)),
               "worker_startup_s": startup,
               "successes": sum(r["success"] for r in results),
               "sac_update_s": update, "sac_update_per_env_step_s": update,
               "device": args.device, "threads": args.threads,
               "observation_size": normalizer.size}
    print(f"residual env ({figures['base']} base, {args.scenario_name}): reset "
          f"{1000 * figures['reset_time_s']:.0f} ms (max {1000 * figures['reset_time_max_s']:.0f}),"
          f" step {1000 * step_time:.0f} ms; {args.episodes} episodes ({steps} steps) in "
          f"{wall:.0f} s on {args.processes} processes: {figures['episodes_per_hour']:.0f} "
          f"episodes/hour (workers' start-up {startup:.0f} s)")
    print(f"SAC update (batch 256, obs {normalizer.size}) on {args.device}: "
          f"{1000 * update:.1f} ms, i.e. {1000 * update:.1f} ms per environment step at one "
          "update per step")
    if args.json:
        print(json.dumps(figures))


if __name__ == "__main__":
    main()
