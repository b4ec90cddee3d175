"""What a rollout worker saves by building its diagram once per setting.

    python benchmarks/rollout_reuse.py [--json] [--rollouts N] [--scenario_name NAME]
                                       [--max_actions M] [--library FILE --encoders SPEC]

Times, in this process (one torch thread, as a worker): N rollouts each on a new diagram
(`eval.rollouts.RunRollout`: build, then run), split into the build (the policy, the diagram and
its simulator) and the episode; then N rollouts on one `RolloutRunner` (built once, reset to each
seed's start: `InsertionEpisode.Reset`), split into the reset and the episode, and checks that
both give the same outcomes. Prints the means and the saving per rollout. The policy is the
scripted insertion, or with --library the kNN policy of that library and --encoders.
"""

from __future__ import annotations

import argparse
import json
import logging
import time

import pydrake.common  # noqa: F401

from mimictouch_drake import INSERTION_SCENARIOS
from mimictouch_drake.scenario import LoadScenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rollouts", type=int, default=3)
    parser.add_argument("--scenario_name", default="Default")
    parser.add_argument("--max_actions", type=int, default=100)
    parser.add_argument("--library")
    parser.add_argument("--encoders", default="random-cpu-0")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    logging.getLogger("drake").setLevel(logging.ERROR)

    import numpy as np
    import torch

    from mimictouch_drake.eval.rollouts import RolloutRunner
    from mimictouch_drake.policies.factory import PolicySpec
    from mimictouch_drake.scenario import RolloutScenario

    torch.set_num_threads(1)
    scenario = LoadScenario(filename=INSERTION_SCENARIOS, scenario_name=args.scenario_name,
                            scenario_text=f"{{controller: {{max_actions: {args.max_actions}}}}}")
    spec = (PolicySpec("knn", library=args.library, encoders=args.encoders) if args.library
            else PolicySpec("scripted"))
    seeds = range(100, 100 + args.rollouts)
    RolloutRunner(scenario, spec)  # loads the policy's files (once per worker either way)

    builds, fresh_runs, fresh = [], [], []
    for seed in seeds:
        start = time.perf_counter()
        runner = RolloutRunner(RolloutScenario(scenario, seed), spec)
        builds.append(time.perf_counter() - start)
        fresh.append(runner.Run(seed))
        fresh_runs.append(fresh[-1].wall_time_s)
    runner = RolloutRunner(scenario, spec)
    resets, reused_runs, reused = [], [], []
    for seed in seeds:
        start = time.perf_counter()
        runner.episode.Reset(seed)
        resets.append(time.perf_counter() - start)
        reused.append(runner.Run(seed))  # resets again (cheap; the figure above is its cost)
        reused_runs.append(reused[-1].wall_time_s)
    result = {"policy": spec.kind, "scenario": args.scenario_name,
              "max_actions": args.max_actions, "rollouts": args.rollouts,
              "build_s": float(np.mean(builds)), "reset_s": float(np.mean(resets)),
              "episode_fresh_s": float(np.mean(fresh_runs)),
              "episode_reused_s": float(np.mean(reused_runs)),
              "identical_outcomes": reused == fresh}
    result["saved_per_rollout_s"] = result["build_s"] - result["reset_s"]
    result["saved_share"] = result["saved_per_rollout_s"] / (result["build_s"]
                                                             + result["episode_fresh_s"])
    if args.json:
        print(json.dumps(result, indent=1))
        return
    print(f"{spec.kind} on {args.scenario_name}, {args.max_actions} actions, "
          f"{args.rollouts} rollouts each way")
    print(f"  new diagram per rollout: build {result['build_s']:.2f} s + episode "
          f"{result['episode_fresh_s']:.2f} s")
    print(f"  one diagram, reset:      reset {result['reset_s']:.3f} s + episode "
          f"{result['episode_reused_s']:.2f} s")
    print(f"  saved per rollout: {result['saved_per_rollout_s']:.2f} s "
          f"({100 * result['saved_share']:.0f}% of a fresh rollout); identical outcomes: "
          f"{result['identical_outcomes']}")


if __name__ == "__main__":
    main()
