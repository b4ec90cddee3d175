"""Collecting demonstrations from a source, with the paper's throughput figures (Table 1).

Throughput is counted in simulated time: each attempt takes its demo's (simulated) duration plus
the source's reset time (putting the peg back and the hand or the robot at the start), modelled
from the paper's Table 1 (`RESET_TIME_S`); `Collect(reset_time=...)` (`collect --reset_time`)
overrides it.

Demos run in the workers of an execution backend (`backends/`: worker processes here, one per
core by default, as rollouts do), and their results are taken in seed order: the dataset, its
flushes and the report are those of a serial run with the same seeds (`Collect`).
"""

from __future__ import annotations

import copy
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from tqdm import tqdm

from mimictouch_drake.backends.backend import CheckProcesses
from mimictouch_drake.data.dataset import append_trajectories, demo_seeds
from mimictouch_drake.demos.human.recording import (HumanDemoConfig, collect_human_demo,
                                                    process_human_demo)
from mimictouch_drake.demos.teleop import OPERATORS, CollectTeleopDemo, DemoResult
from mimictouch_drake.scenario import Scenario

if TYPE_CHECKING:
    from mimictouch_drake.backends.backend import Backend

SOURCES = ("human",) + tuple(OPERATORS)

# The paper's Table 1, from the time it took to collect 20 usable demos with each source: usable
# demos per hour and attempts (20/24, 20/34, 20/52 usable). So one attempt took
# 3600 * 20 / (rate * attempts) s: human 28.8 s, hand guiding 48.1 s, SpaceMouse 72.9 s.
PAPER_TABLE_1 = {"human": (104.0, 24), "handguided": (44.0, 34), "spacemouse": (19.0, 52)}
# How long the demo itself took, s: the appendix gives about 5 s per human trajectory; for the
# teleoperated ones the paper says only that a usable one takes at most 100 actions at 5 Hz, 20 s,
# which we take as their length (so their reset times below are lower bounds).
PAPER_DEMO_TIME_S = {"human": 5.0, "handguided": 20.0, "spacemouse": 20.0}
# The reset, the rest of an attempt, s: human 23.8 (put the peg back, hand to the start), hand
# guiding 28.1 (push the arm back, re-seat the peg), SpaceMouse 52.9 (drive the arm back with the
# mouse, re-seat the peg).
RESET_TIME_S = {source: 3600.0 * 20 / (rate * attempts) - PAPER_DEMO_TIME_S[source]
                for source, (rate, attempts) in PAPER_TABLE_1.items()}


@dataclass
class CollectionReport:
    n: int = 0
    successes: int = 0
    usable: int = 0
    sim_time_s: float = 0.0  # demos plus resets
    demo_time_s: float = 0.0  # the demos alone
    reset_time_s: float = 0.0  # per attempt
    wall_time_s: float = 0.0
    outcomes: dict = field(default_factory=dict)

    def asdict(self) -> dict:
        hours = self.sim_time_s / 3600.0
        return {"n": self.n, "successes": self.successes, "usable": self.usable,
                "sim_hours": hours, "traj_per_hour": self.usable / hours if hours else 0.0,
                "usable_share": self.usable / self.n if self.n else 0.0,
                "demo_time_s": self.demo_time_s, "reset_time_s": self.reset_time_s,
                "wall_time_s": self.wall_time_s, "outcomes": dict(self.outcomes)}


def _collect_one(source: str, scenario: Scenario, scenario_name: str, seed: int,
                 human: HumanDemoConfig) -> DemoResult:
    if source != "human":
        return CollectTeleopDemo(source, scenario, scenario_name=scenario_name, seed=seed)
    raw, info = collect_human_demo(scenario, seed, human)
    trajectory, _ = process_human_demo(raw, info, scenario_name=scenario_name)
    # Usable by the paper's rule (in without slipping, within 100 actions) is the success
    # function, which asks for the peg in the grasp within controller.max_actions (100): a
    # sub-optimal demo that got there counts, as the rule counts it (its label stays "suboptimal").
    return DemoResult(trajectory, info["success"], info["success"], info["sim_time_s"],
                      info["wall_time_s"])


# A worker's state: (source, scenario, scenario_name, human config), from the pool's payload.
def _collect_worker(payload: tuple[str, str, str, HumanDemoConfig],
                    files: dict[str, str]) -> tuple[str, Scenario, str, HumanDemoConfig]:
    source, scenario_yaml, scenario_name, human = payload
    return source, yaml_load_typed(schema=Scenario, data=scenario_yaml), scenario_name, human


def _collect_job(state: tuple[str, Scenario, str, HumanDemoConfig], seed: int) -> tuple:
    """(the demo of `seed`, None, None), or (None, its error, the error's traceback text): an
    error comes back as a result, so that the driver raises it in seed order, after the demos
    of the seeds before it, as a serial run would (and never for a seed a serial run would not
    have reached)."""
    source, scenario, scenario_name, human = state
    try:
        return _collect_one(source, copy.deepcopy(scenario), scenario_name, seed, human), None, None
    except Exception as e:  # noqa: BLE001 - raised by the driver, in seed order
        return None, e, traceback.format_exc()


def Collect(source: str, scenario: Scenario, *, scenario_name: str, n: int, seed: int,
            out: Path | str | None = None, reset_time: float | None = None, flush_every: int = 10,
            human: HumanDemoConfig | None = None, usable_only: bool = False,
            progress: bool = True, processes: int | None = None,
            backend: Backend | None = None) -> CollectionReport:
    """Runs `n` demos from `source` (seeds seed, seed + 1, ...), appends the trajectories to
    the dataset `out` every `flush_every` demos (each append rewrites the file, so appending every
    demo would cost quadratic time) and when the run ends, by an error or Ctrl-C too: no
    finished demo is lost. Counts. `reset_time` (s per attempt) defaults to the source's
    RESET_TIME_S. With `usable_only`, attempts go on (at most 3n) until `n` demos are usable,
    and only those are kept.

    The demos run on `backend` (default: worker processes here) in `processes` workers (default:
    one per core, or per CPU of the Ray cluster, at most the attempts; 1 on the local backend
    runs them here, serially). Whoever runs them, their results are taken in seed order: the
    trajectories, the flushes and the report's counts are those of a serial run. With
    `usable_only` the workers run the next attempts ahead of the n-th usable demo, and the
    attempts past it are dropped (stopped, on the local backend). On an error or Ctrl-C, the
    demos finished before the first one not yet finished are written, in seed order (a demo's
    error is raised when its seed's turn comes, after the demos before it are written).

    `out` is checked before anything is simulated: an existing file must be a dataset, and must
    not hold `source` demos of `scenario_name` with the seeds asked for (the same seed gives the
    same demo: a second copy would leak into the library's leave-one-trajectory-out choice of k);
    the error says which seed to continue from."""
    from mimictouch_drake.backends.local import LocalBackend

    if source not in SOURCES:
        raise ValueError(f"source: expected one of {list(SOURCES)}, got '{source}'")
    reset_time = RESET_TIME_S[source] if reset_time is None else float(reset_time)
    if n <= 0 or not reset_time >= 0:
        raise ValueError(f"n must be > 0 and reset_time >= 0 s, got n={n}, reset_time={reset_time}")
    CheckProcesses(processes)
    attempts = 3 * n if usable_only else n
    seeds = range(seed, seed + attempts)
    if out is not None:
        _CheckOutput(Path(out), source, scenario_name, seeds)
    backend = backend if backend is not None else LocalBackend()
    payload = (source, yaml_dump_typed(scenario), scenario_name, human or HumanDemoConfig())
    report = CollectionReport(reset_time_s=reset_time)
    pending = []  # taken in seed order, not yet appended to `out`
    arrived = {}  # attempt index -> its result, come before an earlier attempt's
    taken = 0  # the attempts taken, in seed order
    start = time.perf_counter()
    bar = tqdm(total=n, desc=f"collect {source}", unit="demo", disable=not progress)
    try:
        with backend.pool(_collect_worker, payload,
                          workers=backend.workers(processes, attempts),
                          describe=lambda s: f"{source} demo seed {s}") as pool:
            results = pool.results(_collect_job, seeds)
            for i, result in results:
                arrived[i] = result
                while taken in arrived and not (usable_only and report.usable == n):
                    demo, error, text = arrived.pop(taken)
                    taken += 1
                    if error is not None:
                        if error.__traceback__ is None:  # it came from a worker process
                            error.add_note(f"in the worker, at seed {seeds[taken - 1]}:\n{text}")
                        raise error
                    report.n += 1
                    report.successes += demo.success
                    report.usable += demo.usable
                    report.demo_time_s += demo.sim_time_s
                    report.sim_time_s += demo.sim_time_s + reset_time
                    outcome = demo.trajectory.outcome
                    report.outcomes[outcome] = report.outcomes.get(outcome, 0) + 1
                    bar.update(1 if demo.usable or not usable_only else 0)
                    if demo.usable or not usable_only:
                        pending.append(demo.trajectory)
                    if out is not None and len(pending) >= flush_every:
                        append_trajectories(out, pending)
                        pending = []
                if usable_only and report.usable == n:
                    results.close()  # the attempts still running are past the n-th usable demo
                    break
    finally:
        bar.close()
        if out is not None and pending:
            append_trajectories(out, pending)  # what finished, even on Ctrl-C
    report.wall_time_s = time.perf_counter() - start
    return report


def _CheckOutput(out: Path, source: str, scenario_name: str, seeds: range) -> None:
    """Fails before any simulation when `out` is not a dataset or already holds these demos."""
    taken = demo_seeds(out, source=source, scenario=scenario_name)  # DatasetError if not one
    clash = sorted(set(taken) & set(seeds))
    if clash:
        shown = ", ".join(map(str, clash[:6])) + (" ..." if len(clash) > 6 else "")
        raise ValueError(f"{out}: already holds {source} demos of {scenario_name} with seeds "
                         f"{shown} ({len(clash)} of those asked for); the same seed gives the "
                         f"same demo again: collect with --seed {max(taken) + 1} to add new ones")


# The paper's sets (section 3.2, 4.2): 100 trajectories of mixed quality for representation
# learning, 20 good ones for the demonstration library, and held-out good ones for testing.
PAPER_SETS = {"representation": (100, False), "library": (20, True), "test": (10, True)}
# On Default, seeds 0-29 of this mix gave 18 successes, 5 sub-optimal and 7 failed demos (4
# careless, 1 quitter, 2 nominal ones whose slide jammed).
PAPER_MIX = {"failure_share": 0.15, "suboptimal_share": 0.15}


def CollectPaperSets(scenario: Scenario, *, scenario_name: str, out_dir: Path | str, seed: int = 0,
                     sizes: dict | None = None, progress: bool = True,
                     processes: int | None = None, backend: Backend | None = None) -> dict:
    """Writes representation.h5, library.h5 and test.h5 of simulated human demos into
    `out_dir`, each from its own seeds; returns each set's report. `sizes` overrides the
    number of trajectories per set (the paper's: 100, 20, 10). The demos run as `Collect`
    runs them, in `processes` workers of `backend`."""
    from pathlib import Path

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    reports = {}
    for k, (name, (n, good)) in enumerate(PAPER_SETS.items()):
        n = (sizes or {}).get(name, n)
        human = HumanDemoConfig() if good else HumanDemoConfig(**PAPER_MIX)
        path = out_dir / f"{name}.h5"
        if path.exists():
            raise FileExistsError(f"{path}: exists; the paper's sets are written to a new folder")
        reports[name] = Collect("human", scenario, scenario_name=scenario_name, n=n,
                                seed=seed + 100_000 * k, out=path, human=human,
                                usable_only=good, progress=progress, processes=processes,
                                backend=backend).asdict()
    return reports
