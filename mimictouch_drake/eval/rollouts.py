"""Closed-loop rollouts: N episodes from randomized start poses, judged by the success function.

Rollout i starts from the scenario's start pose randomized with seed K + i (the paper's domain
randomization of the robot's starting state), so the same K gives the same evaluation, and two
policies evaluated with the same K meet the same starts. Rollouts run in worker processes
(multiprocessing with spawn: each worker builds its own diagrams, and loads the policy's files
once); their outcomes are those of a serial run with the same seeds.

The result: k/N successes with a 95% Wilson score interval, a CSV of outcomes, and on request
standalone Meshcat replays of one success and one failure (re-run serially: an episode is
deterministic given its seed).
"""

from __future__ import annotations

import copy
import csv
import io
import math
import multiprocessing
import os
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING

from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

from mimictouch_drake.files import WriteAtomically
from mimictouch_drake.world import FIXTURES
from mimictouch_drake.policies.factory import MakePolicy, PolicySpec
from mimictouch_drake.scenario import Scenario

if TYPE_CHECKING:
    from pydrake.geometry import Meshcat

    from mimictouch_drake.success import InsertionOutcome

Z_95 = 1.959963984540054  # the standard normal's 97.5% quantile


def WilsonInterval(successes: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (95% for the default z)."""
    if n <= 0 or not 0 <= successes <= n:
        raise ValueError(f"WilsonInterval: need 0 <= successes <= n and n > 0, got {successes}/{n}")
    p = successes / n
    denominator = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denominator
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denominator
    # At k = 0 (k = n) the bound is exactly 0 (1); the formula gives it only up to rounding.
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return low, high


@dataclass
class RolloutOutcome:
    seed: int
    success: bool
    peg_depth_m: float
    lateral_offset_m: float
    in_grasp: bool
    actions: int
    reason: str
    wall_time_s: float = field(default=0.0, compare=False)
    # The kNN policy's nearest neighbour at each of its steps: that action's serial number in
    # its demonstration (the paper's action serial numbers); empty for other policies.
    serials: tuple[int, ...] = ()


def FailureReason(outcome: InsertionOutcome, *, hole_radius: float, success_depth: float,
                  max_actions: int) -> str:
    """Why an InsertionOutcome is not a success, in a few words ("success" when it is)."""
    if outcome.success:
        return "success"
    if not outcome.in_grasp:
        return "peg moved in the grasp"
    if outcome.lateral_offset_m > hole_radius:
        return "missed the hole"
    if outcome.peg_depth_m < success_depth:
        return "not deep enough"
    if outcome.actions > max_actions:
        return "out of actions"
    return "failure"


def RolloutScenario(scenario: Scenario, seed: int) -> Scenario:
    """The scenario of one rollout: its start pose randomized with `seed`."""
    s = copy.deepcopy(scenario)
    s.start.seed = int(seed)
    s.validate()
    return s


def WriteRolloutDiagram(scenario: Scenario, spec: PolicySpec, seed: int, path: str | Path) -> None:
    """The Graphviz picture of the diagram of rollout `seed` (station + controller + policy)."""
    from mimictouch_drake.graphviz import WriteDiagramPicture
    from mimictouch_drake.simulation import MakeInsertionDiagram

    s = RolloutScenario(scenario, seed)
    WriteDiagramPicture(MakeInsertionDiagram(s, policy=MakePolicy(spec, s)), path)


def RunRollout(scenario: Scenario, spec: PolicySpec, seed: int, *,
               meshcat: Meshcat | None = None) -> RolloutOutcome:
    """One episode from the start drawn with `seed`, judged by `success.EvaluateInsertion`."""
    from mimictouch_drake.simulation import InsertionEpisode

    s = RolloutScenario(scenario, seed)
    episode = InsertionEpisode(s, policy=MakePolicy(spec, s), meshcat=meshcat)
    policy = episode.diagram.GetSubsystemByName("controller").GetSubsystemByName("policy")
    serials = []
    on_step = None
    if policy.HasOutputPort("neighbor_serials"):
        port, context = policy.GetOutputPort("neighbor_serials"), policy.GetMyContextFromRoot(
            episode.context)
        # After each period the port holds the choice of the step at its start.
        on_step = lambda: serials.append(int(port.Eval(context)[0]))  # noqa: E731
    result = episode.run(on_step=on_step)
    o = result.outcome
    reason = FailureReason(o, hole_radius=FIXTURES[s.fixture.name].hole_radius,
                           success_depth=s.fixture.success_depth,
                           max_actions=s.controller.max_actions)
    return RolloutOutcome(seed=int(seed), success=o.success, peg_depth_m=o.peg_depth_m,
                          lateral_offset_m=o.lateral_offset_m, in_grasp=o.in_grasp,
                          actions=o.actions, reason=reason, wall_time_s=result.wall_time_s,
                          serials=tuple(serials))


def _worker_init() -> None:
    import logging

    logging.getLogger("drake").setLevel(logging.ERROR)
    try:  # one process per core: torch's own threads would only compete
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass


def _worker_rollout(job) -> RolloutOutcome:
    scenario_yaml, spec, seed = job
    scenario = yaml_load_typed(schema=Scenario, data=scenario_yaml)
    return RunRollout(scenario, spec, seed)


@dataclass
class Evaluation:
    outcomes: list[RolloutOutcome]
    wall_time_s: float
    replays: dict = field(default_factory=dict)  # "success" / "failure" -> replay file

    @property
    def n(self) -> int:
        return len(self.outcomes)

    @property
    def successes(self) -> int:
        return sum(o.success for o in self.outcomes)

    def summary(self) -> dict:
        low, high = WilsonInterval(self.successes, self.n)
        return {"successes": self.successes, "n": self.n, "success_rate": self.successes / self.n,
                "ci_low": low, "ci_high": high, "wall_time_s": self.wall_time_s}

    def csv_text(self) -> str:
        out = io.StringIO()
        writer = csv.DictWriter(out, fieldnames=[f.name for f in fields(RolloutOutcome)])
        writer.writeheader()
        for o in self.outcomes:
            writer.writerow({**asdict(o), "serials": " ".join(map(str, o.serials))})
        return out.getvalue()


def _write_replay(scenario: Scenario, spec: PolicySpec, seed: int, path: Path) -> None:
    from pydrake.geometry import Meshcat

    meshcat = Meshcat()
    meshcat.StartRecording(set_visualizations_while_recording=False)
    RunRollout(scenario, spec, seed, meshcat=meshcat)
    meshcat.StopRecording()
    meshcat.PublishRecording()
    WriteAtomically(path, meshcat.StaticHtml().encode())


def Evaluate(scenario: Scenario, spec: PolicySpec, *, n: int, seed: int,
             processes: int | None = None, csv_path: Path | str | None = None,
             replays_dir: Path | str | None = None,
             progress: bool = True) -> Evaluation:
    """Runs rollouts with seeds seed .. seed + n - 1 in `processes` worker processes (default:
    one per core, at most n; 1 runs them here, serially). Writes the outcomes to `csv_path` and
    replays of the first success and the first failure into `replays_dir` when given."""
    from tqdm import tqdm

    spec.validate()
    if n <= 0:
        raise ValueError(f"n: the number of rollouts must be > 0, got {n}")
    if seed < 0:
        raise ValueError(f"seed: must be >= 0, got {seed}")
    processes = min(n, processes or os.cpu_count() or 1)
    if processes < 1:
        raise ValueError(f"processes: must be >= 1, got {processes}")
    scenario.validate()
    seeds = range(seed, seed + n)
    start = time.perf_counter()
    bar = tqdm(total=n, desc=f"rollouts {spec.kind}", unit="rollout", disable=not progress)
    outcomes = []
    if processes == 1:
        for s in seeds:
            outcomes.append(RunRollout(scenario, spec, s))
            bar.update(1)
    else:
        text = yaml_dump_typed(scenario)
        context = multiprocessing.get_context("spawn")
        with context.Pool(processes, initializer=_worker_init) as pool:
            for outcome in pool.imap(_worker_rollout, [(text, spec, s) for s in seeds]):
                outcomes.append(outcome)
                bar.update(1)
    bar.close()
    evaluation = Evaluation(outcomes, time.perf_counter() - start)
    if csv_path is not None:
        WriteAtomically(Path(csv_path), evaluation.csv_text().encode())
    if replays_dir is not None:
        for label, wanted in (("success", True), ("failure", False)):
            chosen = next((o for o in outcomes if o.success == wanted), None)
            if chosen is not None:
                path = Path(replays_dir) / f"{label}_seed{chosen.seed}.html"
                _write_replay(scenario, spec, chosen.seed, path)
                evaluation.replays[label] = str(path)
    return evaluation
