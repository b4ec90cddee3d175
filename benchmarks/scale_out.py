"""Scale-out: rollouts (or residual episodes) per wall hour on each backend, by worker count.

    python benchmarks/scale_out.py [--json] [--workers 1 2] [--backends local ray]
                                   [--per_worker 3] [--max_actions M] [--episodes]
                                   [--ray_address ADDRESS] [--project 64]

For each backend and worker count W: a warm-up round of W jobs (the workers' start-up: a process
or actor each, its imports, its state), then W * per_worker jobs timed. Prints, per row:
* jobs per wall hour, and the speed-up over the same backend's first row;
* each job's own time (measured inside the worker) and its overhead (from sending the job to
  having its result, less its own time: scheduling, serialization, transfer), in seconds and as a
  fraction of the own time (the goal on Ray: <= 5%);
* the start-up.
Then the projection for `--project` workers (default 64) of the Ray backend from the measured
own time and overhead, with its assumptions.

Jobs: rollouts of the scripted insertion on Default (`eval.rollouts.RunRollout`), or with
--episodes the residual environment's episodes over the scripted insertion (zero residual,
`rl.collect.EpisodeWorkers`, as train-residual collects them). Without --ray_address the Ray
backend starts a local instance on this machine.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import statistics
import time

import pydrake.common  # noqa: F401
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

from mimictouch_drake import INSERTION_SCENARIOS
from mimictouch_drake.scenario import LoadScenario, Scenario


def _rollout_setup(scenario_yaml: str, files: dict) -> Scenario:
    return yaml_load_typed(schema=Scenario, data=scenario_yaml)


def _rollout(scenario: Scenario, seed: int) -> dict:
    from mimictouch_drake.eval.rollouts import RunRollout
    from mimictouch_drake.policies.factory import PolicySpec

    o = RunRollout(scenario, PolicySpec("scripted"), seed)
    return {"seed": o.seed, "success": o.success, "steps": o.actions}


def _measure(backend, workers: int, per_worker: int, scenario: Scenario,
             episodes: bool) -> dict:
    """One row: warm-up round, then the timed round, on `backend` with `workers` workers."""
    t0 = time.perf_counter()
    if episodes:
        from mimictouch_drake.rl.collect import EpisodeWorkers
        from mimictouch_drake.rl.training import CalibrateNormalizer

        spec = _env_spec(scenario, CalibrateNormalizer(scenario, "random-cpu-0"))
        pool = EpisodeWorkers(spec, workers, backend=backend)
        t0 = time.perf_counter()
        with pool:
            pool.run([(None, 10_000 + i, 0, True) for i in range(workers)])
            startup = time.perf_counter() - t0
            t1 = time.perf_counter()
            results = pool.run([(None, 20_000 + i, 0, True)
                                for i in range(workers * per_worker)])
            wall = time.perf_counter() - t1
            timings = list(pool.timings.values())
        successes = sum(r["success"] for r in results)
        steps = statistics.mean(r["steps"] for r in results)
    else:
        with backend.pool(_rollout_setup, yaml_dump_typed(scenario), workers=workers,
                          describe=lambda s: f"rollout seed {s}") as pool:
            pool.map(_rollout, range(10_000, 10_000 + workers))
            startup = time.perf_counter() - t0
            pool.timings.clear()
            t1 = time.perf_counter()
            results = pool.map(_rollout, range(20_000, 20_000 + workers * per_worker))
            wall = time.perf_counter() - t1
            timings = list(pool.timings.values())
        successes = sum(r["success"] for r in results)
        steps = statistics.mean(r["steps"] for r in results)
    own = statistics.mean(t[0] for t in timings)
    overhead = statistics.mean(t[1] - t[0] for t in timings)
    n = workers * per_worker
    return {"backend": backend.kind, "workers": workers, "jobs": n, "wall_s": wall,
            "per_hour": 3600.0 * n / wall, "own_s": own, "overhead_s": overhead,
            "overhead_fraction": overhead / own, "startup_s": startup, "successes": successes,
            "steps": steps}


def _env_spec(scenario: Scenario, normalizer):  # noqa: ANN202
    from mimictouch_drake.rl.collect import EnvSpec

    return EnvSpec(scenario_yaml=yaml_dump_typed(scenario), encoders="random-cpu-0", library=None,
                   normalizer=normalizer.to_dict(), reward={})


def Projection(rows: list[dict], workers: int, update_s: float | None = None) -> dict:
    """Jobs per hour on `workers` Ray workers from the Ray rows' measured own time and overhead;
    with `update_s` (episodes), also the cap the learner's SAC updates put on training."""
    ray_rows = [r for r in rows if r["backend"] == "ray"] or rows
    own = min(r["own_s"] for r in ray_rows)  # the least loaded measurement of the job itself
    overhead = max(r["overhead_s"] for r in ray_rows)
    projection = {"workers": workers, "per_hour": workers * 3600.0 / (own + overhead),
                  "own_s": own, "overhead_s": overhead}
    projection["assumptions"] = [
                f"one worker per core, each core as fast as the fastest measured here ({own:.2f} s "
                "per job)",
                f"the largest overhead per job measured here ({1000 * overhead:.1f} ms) holds on "
                "the cluster (a LAN adds about a millisecond per job: a job sends a seed and "
                "returns about a kilobyte; an episode sends the actor's weights, about 0.3 MB)",
                "enough jobs to keep every worker busy (a round of N jobs on W workers takes "
                "ceil(N / W) job times: 100 rollouts on 64 workers is 2 rounds)",
                "the driver keeps up: per rollout it rewrites the outcomes CSV; for residual "
                "SAC the learner's updates run between collections and are not in this figure"]
    if update_s is not None:
        steps = statistics.mean(r["steps"] for r in rows)
        projection["learner_cap_per_hour"] = 3600.0 / (steps * update_s)
        projection["assumptions"].append(
            f"training, not collection alone: at one SAC update per environment step "
            f"({1000 * update_s:.0f} ms each, --update_s) and {steps:.0f} steps per episode the "
            f"one learner caps training at {projection['learner_cap_per_hour']:.0f} episodes "
            "per hour whatever the workers (a GPU, --device cuda, or fewer updates per step "
            "raise it)")
    return projection


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--backends", nargs="+", default=["local", "ray"],
                        choices=["local", "ray"])
    parser.add_argument("--per_worker", type=int, default=3, help="timed jobs per worker")
    parser.add_argument("--max_actions", type=int, help="cap on the policy's actions")
    parser.add_argument("--episodes", action="store_true",
                        help="residual episodes instead of rollouts")
    parser.add_argument("--ray_address", help="the Ray cluster to join (default: a local one)")
    parser.add_argument("--project", type=int, default=64, help="workers of the projection")
    parser.add_argument("--update_s", type=float, default=0.048,
                        help="with --episodes: one SAC update's time for the learner's cap "
                             "(default 48 ms: docs/residual.md, CPU, one torch thread)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    logging.getLogger("drake").setLevel(logging.ERROR)

    from mimictouch_drake.backends.factory import MakeBackend

    text = "{}" if args.max_actions is None else "{controller: {max_actions: %d}}" % (
        args.max_actions)
    scenario = LoadScenario(filename=INSERTION_SCENARIOS, scenario_name="Default",
                            scenario_text=text)
    rows = []
    for kind in args.backends:
        with MakeBackend(kind, address=args.ray_address if kind == "ray" else None) as backend:
            for w in args.workers:
                rows.append(_measure(backend, w, args.per_worker, scenario, args.episodes))
                r = rows[-1]
                print(f"{kind:5s} {w:3d} workers: {r['jobs']} {'episodes' if args.episodes else 'rollouts'} "
                      f"in {r['wall_s']:.1f} s = {r['per_hour']:.0f}/hour; own {r['own_s']:.2f} s, "
                      f"overhead {1000 * r['overhead_s']:.1f} ms "
                      f"({100 * r['overhead_fraction']:.2f}%); start-up {r['startup_s']:.1f} s",
                      flush=True)
    for r in rows:
        first = next(x for x in rows if x["backend"] == r["backend"])
        r["speedup"] = r["per_hour"] / first["per_hour"]
    projection = Projection(rows, args.project, args.update_s if args.episodes else None)
    what = "episodes" if args.episodes else "rollouts"
    print(f"\n| backend | workers | {what} per hour | speed-up | own time per job | overhead "
          "per job | start-up |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['backend']} | {r['workers']} | {r['per_hour']:.0f} | {r['speedup']:.2f}x | "
              f"{r['own_s']:.2f} s | {1000 * r['overhead_s']:.1f} ms "
              f"({100 * r['overhead_fraction']:.2f}%) | {r['startup_s']:.1f} s |")
    print(f"\nprojected for {args.project} Ray workers: {projection['per_hour']:.0f} {what} per "
          f"hour ({math.ceil(projection['per_hour'] / 60)} per minute), assuming:")
    for a in projection["assumptions"]:
        print(f"  - {a}")
    if args.json:
        print(json.dumps({"jobs": what, "scenario": "Default", "max_actions": args.max_actions,
                          "rows": rows, "projection": projection}))


if __name__ == "__main__":
    main()
