"""How long a pool of local workers takes to start: forked from the fork server against spawned.

    python benchmarks/pool_start.py [--json] [--pools 3] [--workers 2]

Opens `--pools` pools of the local backend one after another, each running one job per worker
that imports what a rollout worker imports, and times each from opening to its last result; then
the same with spawned processes (what the backend did before the fork server). The first
forked pool also starts the server (its imports); every later one forks from it. A program that
opens several pools (the pipeline, the paper run, the test suite) saves the difference on each.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor


def _setup(payload, files):
    return payload


def _imports(state, job):
    import mimictouch_drake.eval.rollouts  # noqa: F401
    import pydrake.all  # noqa: F401
    import torch  # noqa: F401

    return job


def _spawned(workers: int) -> float:
    start = time.perf_counter()
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        list(pool.map(_imports, [None] * workers, range(workers)))
    return time.perf_counter() - start


def _local(workers: int) -> float:
    from mimictouch_drake.backends.local import LocalBackend

    start = time.perf_counter()
    with LocalBackend().pool(_setup, None, workers=workers) as pool:
        pool.map(_imports, range(workers))
    return time.perf_counter() - start


def main() -> None:
    from mimictouch_drake.backends.local import StartMethod

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pools", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    if args.pools < 1 or args.workers < 2:
        parser.error("--pools must be >= 1 and --workers >= 2 (one worker runs in this process)")
    local = [_local(args.workers) for _ in range(args.pools)]
    spawned = [_spawned(args.workers) for _ in range(args.pools)]
    result = {"start_method": StartMethod(), "workers": args.workers, "local_s": local,
              "spawned_s": spawned,
              "saved_per_later_pool_s": (sum(spawned[1:]) - sum(local[1:])) / max(1, args.pools - 1)}
    if args.json:
        print(json.dumps(result, indent=1))
        return
    print(f"local backend ({result['start_method']}), {args.workers} workers: "
          + ", ".join(f"{s:.2f}" for s in local) + " s per pool")
    print("spawned: " + ", ".join(f"{s:.2f}" for s in spawned) + " s per pool")
    print(f"saved per pool after the first: {result['saved_per_later_pool_s']:.2f} s")


if __name__ == "__main__":
    main()
