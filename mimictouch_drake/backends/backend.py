"""The contract of an execution backend (`factory.MakeBackend` makes one), and what every worker
does first.

A `Backend` makes `WorkerPool`s. A pool has `workers` workers; each builds a state once with
`setup(payload, files)` (its diagram, its loaded policy) and then runs jobs on it with
`run(state, job)`. `files` maps names to file paths: the backend sees that each worker has
those files (the same paths here; copies sent as bytes on a cluster) and hands `setup` the paths
where they lie for it. `setup` and `run` are module-level functions (they are pickled by name).

Results come back by the job's index, so a caller gets them in its own order whoever ran them.
A job whose worker died (killed, out of memory, its node gone) is run again on a new worker, at
most `MAX_TRIES` times in all; the pool logs each retry and keeps it in `retries`. Leaving a pool
on an exception (Ctrl-C, SIGTERM) stops its workers at once.
"""

from __future__ import annotations

import logging
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

MAX_TRIES = 3  # runs of one job, in all, when its workers keep dying

logger = logging.getLogger("mimictouch_drake.backends")

Setup = Callable[[Any, dict[str, str]], Any]  # (payload, {name: file path}) -> the worker's state
Run = Callable[[Any, Any], Any]  # (state, job) -> the job's result


def PrepareWorkerProcess() -> None:
    """What a worker process does first: Drake's notices quieted, torch on one thread (one worker
    per core: torch's own threads would only compete, and one thread gives the same numbers as a
    run here at one thread)."""
    logging.getLogger("drake").setLevel(logging.ERROR)
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass


def TimedRun(run: Run, state: Any, job: Any) -> tuple[Any, float]:
    """(run(state, job), the seconds it took): what a worker sends back."""
    start = time.perf_counter()
    result = run(state, job)
    return result, time.perf_counter() - start


class KeepRandomState:
    """Restores torch's, numpy's and Python's global random states on exit."""

    def __enter__(self):
        import random

        import numpy as np
        import torch

        self._state = (torch.get_rng_state(), np.random.get_state(), random.getstate())
        return self

    def __exit__(self, *exc):
        import random

        import numpy as np
        import torch

        torch.set_rng_state(self._state[0])
        np.random.set_state(self._state[1])
        random.setstate(self._state[2])
        return False


@dataclass(frozen=True)
class Retry:
    index: int  # the job's index in the jobs given to `results`
    job: str  # the job, as the pool's `describe` names it
    failed_try: int  # which run of it was lost (1: the first)
    reason: str  # what the backend said of the worker's end


class WorkerPool(ABC):
    """`workers` workers, each with the state `setup(payload, files)` built once. Use as a context
    manager."""

    def __init__(self, setup: Setup, payload: Any, *, files: dict[str, str], workers: int,
                 describe: Callable[[Any], str] | None = None):
        if workers < 1:
            raise ValueError(f"workers: must be >= 1, got {workers}")
        self.setup, self.payload, self.files, self.workers = setup, payload, dict(files), workers
        self.describe = describe or (lambda job: f"job {job!r}")
        self.retries: list[Retry] = []
        # Job index -> (seconds in the worker, seconds from sending it to having its result).
        self.timings: dict[int, tuple[float, float]] = {}

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    @abstractmethod
    def results(self, run: Run, jobs: Sequence) -> Iterator[tuple[int, Any]]:
        """(index in `jobs`, result) for each job as it finishes: every job exactly once."""

    def map(self, run: Run, jobs: Sequence) -> list:
        """The results of `jobs`, in their order."""
        jobs = list(jobs)
        out: list = [None] * len(jobs)
        for i, result in self.results(run, jobs):
            out[i] = result
        return out

    def _lost(self, indices: Sequence[int], jobs: Sequence, tries: list[int], reason: str) -> None:
        """A worker died with the jobs `indices` on it: each is counted, logged and kept in
        `retries`; once one of them has been lost MAX_TRIES times, the run ends with an error."""
        for i in indices:
            tries[i] += 1
            what = self.describe(jobs[i])
            if tries[i] >= MAX_TRIES:
                raise RuntimeError(f"{what}: its worker died {tries[i]} times (last: {reason}); "
                                   "giving up")
            self.retries.append(Retry(i, what, tries[i], reason))
            logger.warning(f"{what}: its worker died ({reason}); running it again (try "
                           f"{tries[i] + 1} of {MAX_TRIES})")


def CheckProcesses(processes: int | None) -> None:
    """A run's `processes`: a number of workers (>= 1), or None for the backend's default."""
    if processes is not None and processes < 1:
        raise ValueError(f"processes: must be >= 1, got {processes}")


class Backend(ABC):
    """Where a run's workers are. Use as a context manager (or call `close`) to give back what
    it started."""

    kind = ""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def close(self) -> None:
        """Gives back what the backend started (nothing by default)."""

    @abstractmethod
    def default_workers(self) -> int:
        """How many workers a run gets when it names no number (one per core or CPU)."""

    def workers(self, processes: int | None, jobs: int) -> int:
        """The workers of a run of `jobs` jobs that asked for `processes` (None: the default),
        never more than one per job."""
        CheckProcesses(processes)
        return max(1, min(jobs, processes or self.default_workers()))

    @abstractmethod
    def pool(self, setup: Setup, payload: Any, *, files: dict[str, str] | None = None,
             workers: int, describe: Callable[[Any], str] | None = None) -> WorkerPool:
        """A pool of `workers` workers (see the module docstring)."""
