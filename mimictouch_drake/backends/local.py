"""The local backend: worker processes on this machine (each building its state once at its first
job), or this process itself for one worker.

Where the platform has it (Linux, macOS), the workers are forked from multiprocessing's fork
server, a clean process started once per program that imports `PRELOAD` (Drake, torch and the
worker modules) when the first pool opens: a later pool's workers start in a few hundredths of a
second instead of the 3-4 s a spawned worker spends importing (`benchmarks/pool_start.py`), which
the pipeline, the paper run and the tests pay once per evaluation. Each worker takes its parent's
working directory and environment as they are when its pool opens, as a spawned one would.
Elsewhere they are spawned.

At most one job per worker is in flight, so when a worker process dies (the executor then fails
every job in flight with BrokenProcessPool) the jobs lost are the ones that were running: they
are run again in a new set of processes. Leaving the pool on an exception terminates its
processes instead of waiting for their episodes to end, and so does leaving `results` before its
last job (a caller that needs no more, as `Collect` once it has its n-th usable demo): the jobs
still running are stopped, and the pool's next `results` starts new processes.
"""

from __future__ import annotations

import multiprocessing
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from mimictouch_drake.backends.backend import (Backend, KeepRandomState, PrepareWorkerProcess,
                                               Run, Setup, TimedRun, WorkerPool)

# What the fork server imports before it forks a worker: what every pool's setup imports.
PRELOAD = ("torch", "pydrake.all", "mimictouch_drake.eval.rollouts",
           "mimictouch_drake.demos.collect", "mimictouch_drake.rl.collect")

# In a worker process: its pool's setup, payload and files, and the state once built.
_worker: dict = {}


def StartMethod() -> str:
    """The start method of the workers: 'forkserver' where the platform has it, else 'spawn'."""
    return "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"


def _context():
    context = multiprocessing.get_context(StartMethod())
    if context.get_start_method() == "forkserver":
        # "__main__" first: a script's own setup functions unpickle in the workers as in spawn
        context.set_forkserver_preload(["__main__", *PRELOAD])
    return context


def _init_worker(setup: Setup, payload: Any, files: dict[str, str], cwd: str,
                 environ: dict[str, str], owner: int) -> None:
    # the fork server's directory and environment are those of when it started: take the pool's
    os.chdir(cwd)
    os.environ.clear()
    os.environ.update(environ)
    threading.Thread(target=_end_with, args=(owner,), daemon=True).start()
    PrepareWorkerProcess()
    _worker.clear()
    _worker.update(setup=setup, payload=payload, files=files)


def _end_with(owner: int) -> None:
    """Ends this worker within a second of the process that opened its pool (a forked worker's
    parent is the fork server): a pool whose owner was killed outright (SIGKILL, or a signal
    without a handler) leaves no workers behind, nor the server they keep alive."""
    while True:
        time.sleep(1.0)
        try:
            os.kill(owner, 0)
        except (ProcessLookupError, PermissionError):  # gone, or its pid is someone else's
            os._exit(1)


def _run_job(run: Run, job: Any) -> tuple[Any, float]:
    # The state is built at the first job, not in the initializer: an error there (a bad file)
    # then comes back with the job, instead of breaking the pool.
    if "state" not in _worker:
        _worker["state"] = _worker["setup"](_worker["payload"], _worker["files"])
    return TimedRun(run, _worker["state"], job)


class LocalPool(WorkerPool):
    """`workers` worker processes, or this process when `workers` is 1."""

    def __init__(self, setup: Setup, payload: Any, *, files: dict[str, str], workers: int,
                 describe: Callable[[Any], str] | None = None):
        super().__init__(setup, payload, files=files, workers=workers, describe=describe)
        self._executor = None
        self._state = None

    def __enter__(self):
        if self.workers == 1:
            with KeepRandomState():  # building encoders may seed torch; the caller's RNG stays
                self._state = self.setup(self.payload, self.files)
        else:
            self._executor = self._new_executor()
        return self

    def __exit__(self, exc_type, *exc):
        if self._executor is not None:
            self._stop(terminate=exc_type is not None)
        return False

    def _new_executor(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(self.workers, mp_context=_context(), initializer=_init_worker,
                                   initargs=(self.setup, self.payload, self.files, os.getcwd(),
                                             dict(os.environ), os.getpid()))

    def _stop(self, *, terminate: bool) -> None:
        executor, self._executor = self._executor, None
        if not terminate:
            executor.shutdown(wait=True, cancel_futures=True)
            return
        # Python 3.14 has executor.terminate_workers(); before it, the processes themselves.
        processes = list((executor._processes or {}).values())
        for p in processes:
            p.terminate()
        for p in processes:
            p.join(timeout=5)
            if p.is_alive():
                p.kill()
                p.join(timeout=5)
        # A worker killed while it wrote a large result leaves half a message in the result pipe,
        # and the executor's manager thread then waits in recv() for the rest forever, so the
        # program never exits (the interpreter joins that thread; seen once in a CI run). The
        # workers are gone: closing this process's own write end, the last one, gives that read
        # its end of file, and the thread ends as for a broken pool.
        queue = getattr(executor, "_result_queue", None)
        if queue is not None:
            queue._writer.close()
        executor.shutdown(wait=False, cancel_futures=True)

    def results(self, run: Run, jobs: Sequence) -> Iterator[tuple[int, Any]]:
        jobs = list(jobs)
        if self._executor is None and self.workers == 1:
            yield from self._here(run, jobs)
            return
        if self._executor is None:
            raise RuntimeError("LocalPool: use it as a context manager (with ... as pool)")
        pending, running = deque(range(len(jobs))), {}  # future -> (index, when sent)
        tries = [0] * len(jobs)
        try:
            while pending or running:
                while pending and len(running) < self.workers:
                    i = pending.popleft()
                    future = self._executor.submit(_run_job, run, jobs[i])
                    running[future] = (i, time.perf_counter())
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                broken = any(isinstance(f.exception(), BrokenProcessPool) for f in done)
                finished = list(running) if broken else list(done)
                lost = []
                for future in finished:
                    i, sent = running.pop(future)
                    error = future.exception()  # after a break every future ends soon
                    if isinstance(error, BrokenProcessPool):
                        lost.append(i)
                        continue
                    if error is not None:
                        raise error
                    result, seconds = future.result()
                    self.timings[i] = (seconds, time.perf_counter() - sent)
                    yield i, result
                if lost:
                    self._lost(lost, jobs, tries, "a worker process ended abruptly")
                    self._stop(terminate=True)
                    self._executor = self._new_executor()
                    pending.extendleft(reversed(lost))
        finally:
            if running:  # left before the last job, by the caller or an error: stop the rest
                self._stop(terminate=True)
                self._executor = self._new_executor()

    def _here(self, run: Run, jobs: list) -> Iterator[tuple[int, Any]]:
        """The jobs in this process, in order, at one torch thread as in a worker."""
        import torch

        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            for i, job in enumerate(jobs):
                result, seconds = TimedRun(run, self._state, job)
                self.timings[i] = (seconds, seconds)
                yield i, result
        finally:
            torch.set_num_threads(threads)


class LocalBackend(Backend):
    """Worker processes on this machine: one per core by default."""

    kind = "local"

    def default_workers(self) -> int:
        return os.cpu_count() or 1

    def pool(self, setup: Setup, payload: Any, *, files: dict[str, str] | None = None,
             workers: int, describe: Callable[[Any], str] | None = None) -> LocalPool:
        return LocalPool(setup, payload, files=files or {}, workers=workers, describe=describe)
