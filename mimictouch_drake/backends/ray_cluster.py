"""The Ray backend: each worker is a Ray actor (one CPU) that builds its state once.

Without an address it starts a local Ray instance on this machine, bound to the loopback
interface, and stops it when closed; with one it joins that cluster ("auto": the one `ray start`
made here) and leaves it running. The pool's payload and files go into Ray's object store once
(the files as bytes: a remote node need not have the driver's paths) and each actor writes its
copies into a folder of its own. A job whose actor died is run again on a new actor; Ctrl-C or
SIGTERM kills the pool's actors (and the local instance), so nothing of the run goes on.
"""

from __future__ import annotations

import atexit
import logging
import os
import shutil
import signal
import tempfile
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

from mimictouch_drake.backends.backend import (Backend, PrepareWorkerProcess, Run, Setup,
                                               TimedRun, WorkerPool, logger)
from mimictouch_drake.backends.shipping import PackFiles, UnpackFiles

INSTALL = "pip install 'mimictouch_drake[ray]'"
# Ray's switch for a node that only talks to itself: with it at 0 every Ray process of a local
# instance listens on 127.0.0.1 (read when ray is imported, so set before).
LOOPBACK_ONLY = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"


def RequireRay() -> ModuleType:
    """The `ray` module, or an error saying how to install it."""
    try:
        import ray
    except ImportError:
        raise RuntimeError(f"the ray backend needs Ray, which is not installed: {INSTALL} "
                           "(or pip install ray), on every node of the cluster") from None
    return ray


FOLDER_PREFIX = "mimictouch-worker-"  # + the actor's pid: its copies of the pool's files


def _RemoveFoldersOfGoneWorkers() -> None:
    """Removes the folders of this node's actors that were killed (a killed actor cannot remove
    its own), as a new actor starts."""
    for folder in Path(tempfile.gettempdir()).glob(FOLDER_PREFIX + "*-*"):
        pid = folder.name[len(FOLDER_PREFIX):].split("-", 1)[0]
        if not pid.isdigit():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            shutil.rmtree(folder, ignore_errors=True)
        except PermissionError:  # another user's live process
            pass


class _Worker:
    """A Ray actor: the state of its pool, built once, and the jobs run on it."""

    def __init__(self):
        PrepareWorkerProcess()
        self._state, self._error = None, None
        _RemoveFoldersOfGoneWorkers()
        self._folder = tempfile.mkdtemp(prefix=f"{FOLDER_PREFIX}{os.getpid()}-")
        atexit.register(shutil.rmtree, self._folder, ignore_errors=True)

    def setup(self, setup: Setup, payload: Any, packed: dict) -> None:
        try:
            self._state = setup(payload, UnpackFiles(packed, Path(self._folder)))
        except Exception as e:  # noqa: BLE001 - given back with the first job
            self._error = e

    def run(self, run: Run, job: Any) -> tuple[Any, float]:
        if self._error is not None:
            raise self._error
        return TimedRun(run, self._state, job)

    def close(self) -> None:
        shutil.rmtree(self._folder, ignore_errors=True)


class RayPool(WorkerPool):
    """`workers` actors of one CPU each (at most the cluster's CPUs)."""

    def __init__(self, backend: RayBackend, setup: Setup, payload: Any, *,
                 files: dict[str, str], workers: int,
                 describe: Callable[[Any], str] | None = None):
        super().__init__(setup, payload, files=files, workers=workers, describe=describe)
        self._backend = backend
        self._actors: list = []

    def __enter__(self):
        ray = self._backend.connect()
        cpus = self._backend.default_workers()
        if self.workers > cpus:
            logger.warning(f"ray: {self.workers} workers asked for, the cluster has {cpus} CPUs; "
                           f"running {cpus}")
            self.workers = cpus
        self._refs = (ray.put(self.payload), ray.put(PackFiles(self.files)))
        self._actor_class = ray.remote(num_cpus=1, max_restarts=0)(_Worker)
        try:
            self._actors = [self._new_actor() for _ in range(self.workers)]
        except BaseException:
            self._kill_all()
            raise
        return self

    def __exit__(self, exc_type, *exc):
        if exc_type is None:  # the actors remove their copies of the files first
            try:
                self._backend.ray.get([a.close.remote() for a in self._actors], timeout=30)
            except Exception:  # noqa: BLE001 - an actor gone: its folder stays in /tmp
                pass
        self._kill_all()
        return False

    def _new_actor(self):  # noqa: ANN202 - an actor handle
        actor = self._actor_class.remote()
        actor.setup.remote(self.setup, *self._refs)  # runs before any job sent to the actor
        return actor

    def _kill_all(self) -> None:
        ray = self._backend.ray
        for actor in self._actors:
            try:
                ray.kill(actor, no_restart=True)
            except Exception:  # noqa: BLE001 - already gone, or the instance is
                pass
        self._actors = []

    def results(self, run: Run, jobs: Sequence) -> Iterator[tuple[int, Any]]:
        ray = self._backend.ray
        from ray.exceptions import (NodeDiedError, ObjectLostError, RayActorError, RayTaskError,
                                    WorkerCrashedError)

        jobs = list(jobs)
        if not self._actors:
            raise RuntimeError("RayPool: use it as a context manager (with ... as pool)")
        pending, running = deque(range(len(jobs))), {}  # ref -> (index, actor slot, when sent)
        idle = list(range(len(self._actors)))
        tries = [0] * len(jobs)
        while pending or running:
            while pending and idle:
                slot, i = idle.pop(), pending.popleft()
                ref = self._actors[slot].run.remote(run, jobs[i])
                running[ref] = (i, slot, time.perf_counter())
            ready, _ = ray.wait(list(running), num_returns=1, timeout=1.0)  # 1 s: signals
            for ref in ready:
                i, slot, sent = running.pop(ref)
                try:
                    result, seconds = ray.get(ref)
                except RayTaskError as e:  # the job's own error: the run ends with it
                    cause = e.cause if isinstance(e.cause, Exception) else None
                    if cause is None:
                        raise
                    raise cause from e
                except (RayActorError, WorkerCrashedError, NodeDiedError, ObjectLostError) as e:
                    self._lost([i], jobs, tries, f"{type(e).__name__}: "
                               f"{str(e).strip().splitlines()[0][:200]}")
                    try:
                        ray.kill(self._actors[slot], no_restart=True)
                    except Exception:  # noqa: BLE001 - it is gone already
                        pass
                    self._actors[slot] = self._new_actor()
                    idle.append(slot)
                    pending.appendleft(i)
                    continue
                self.timings[i] = (seconds, time.perf_counter() - sent)
                idle.append(slot)
                yield i, result


class RayBackend(Backend):
    """Ray actors: on a local instance started here (`address` None) or on the cluster at
    `address` ("auto": the running one). `num_cpus`: the local instance's CPUs (default: all)."""

    kind = "ray"

    def __init__(self, address: str | None = None, *, num_cpus: int | None = None):
        if address is not None and not address.strip():
            raise ValueError("ray_address: empty; give host:port, ray://host:port or auto")
        self.address, self.num_cpus = address, num_cpus
        if address is None:
            os.environ.setdefault(LOOPBACK_ONLY, "0")
        self.ray = RequireRay()
        self._started = False

    def __enter__(self):
        if self.address is not None:  # a wrong address fails now, not after the run's first stages
            self.connect()
        return self

    def connect(self) -> ModuleType:
        """Ray, connected (a Ray already initialized in this process is used as it is)."""
        ray = self.ray
        if ray.is_initialized():
            return ray
        main = threading.current_thread() is threading.main_thread()
        previous = signal.getsignal(signal.SIGTERM) if main else None
        try:
            if self.address is None:
                ray.init(num_cpus=self.num_cpus, include_dashboard=False,
                         logging_level=logging.WARNING)
            else:
                ray.init(address=self.address, logging_level=logging.WARNING)
        except ConnectionError as e:
            raise RuntimeError(f"ray_address {self.address}: cannot connect ({e}); start the "
                               "cluster with `ray start --head` (README, Running on a cluster)"
                               ) from None
        finally:
            if previous is not None:  # ray.init puts in its own SIGTERM handler; ours stays
                signal.signal(signal.SIGTERM, previous)
        self._started = True
        return ray

    def close(self) -> None:
        if self._started and self.ray.is_initialized():
            self.ray.shutdown()
        self._started = False

    def default_workers(self) -> int:
        return max(1, int(self.connect().cluster_resources().get("CPU", 1)))

    def pool(self, setup: Setup, payload: Any, *, files: dict[str, str] | None = None,
             workers: int, describe: Callable[[Any], str] | None = None) -> RayPool:
        return RayPool(self, setup, payload, files=files or {}, workers=workers,
                       describe=describe)
