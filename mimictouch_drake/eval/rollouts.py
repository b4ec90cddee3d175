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

from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

from mimictouch_drake.files import WriteAtomically
from mimictouch_drake.scenario import FIXTURES, Scenario

POLICIES = ("knn", "openloop", "scripted")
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


@dataclass(frozen=True)
class PolicySpec:
    """What a worker needs to build one rollout's policy; plain strings, so it pickles.

    kind "knn": `library` (a DemoLibrary file) and `encoders` (a checkpoint directory, or
    "random-<profile>-<seed>" for randomly initialized encoders) and optionally `weights`
    ((w_T, w_A, w_pose), replacing the library's own: the modality ablation); "openloop":
    `demo` (a dataset file) and `demo_index` (which trajectory's actions to replay);
    "scripted": the scripted insertion, which believes the hole is where the scenario's script
    says.
    """

    kind: str
    library: str | None = None
    encoders: str | None = None
    demo: str | None = None
    demo_index: int = 0
    weights: tuple[float, float, float] | None = None

    def validate(self) -> None:
        if self.kind not in POLICIES:
            raise ValueError(f"policy: expected one of {list(POLICIES)}, got '{self.kind}'")
        if self.kind == "knn" and not (self.library and self.encoders):
            raise ValueError("policy knn: needs a library file (--library) and the encoders it "
                             "was built with (--encoders)")
        if self.kind == "openloop":
            if not self.demo:
                raise ValueError("policy openloop: needs a demonstration dataset (--demo)")
            if self.demo_index < 0:
                raise ValueError(f"policy openloop: demo_index must be >= 0, got {self.demo_index}")
        if self.kind == "knn" and not Path(self.library).is_file():
            raise ValueError(f"policy knn: library file {self.library} does not exist")
        if self.kind == "openloop" and not Path(self.demo).is_file():
            raise ValueError(f"policy openloop: demonstration file {self.demo} does not exist")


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


def FailureReason(outcome, *, hole_radius: float, success_depth: float, max_actions: int) -> str:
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


# Per process: what the policies' files hold, loaded once (keyed by path and modification time).
_loaded: dict = {}


def LoadEncoders(encoders: str):
    """Encoders from a checkpoint directory, or random ones for "random-<profile>-<seed>"."""
    from mimictouch_drake.learning.encoders import Encoders

    if encoders.startswith("random-") and not Path(encoders).exists():
        parts = encoders.split("-")
        if len(parts) != 3 or not parts[2].isdigit():
            raise ValueError(f"encoders '{encoders}': expected a checkpoint directory or "
                             "random-<profile>-<seed>")
        return Encoders.random(profile=parts[1], seed=int(parts[2]))
    return Encoders.load(encoders)


def MakePolicy(spec: PolicySpec, scenario: Scenario):
    """A new policy system for one rollout (None: the controller's scripted insertion)."""
    if spec.kind == "scripted":
        return None
    if spec.kind == "openloop":
        from mimictouch_drake.systems.open_loop_policy import OpenLoopPolicy

        key = ("openloop", spec.demo, os.path.getmtime(spec.demo), spec.demo_index)
        if key not in _loaded:
            from mimictouch_drake.data.dataset import read_dataset

            trajectories = read_dataset(spec.demo, load_raw=False)
            if spec.demo_index >= len(trajectories):
                raise ValueError(f"{spec.demo}: holds {len(trajectories)} trajectories; there is "
                                 f"no demo_index {spec.demo_index}")
            _loaded[key] = trajectories[spec.demo_index]
        return OpenLoopPolicy.FromTrajectory(_loaded[key], rate=scenario.controller.policy_rate)
    from mimictouch_drake.learning.knn import DemoLibrary
    from mimictouch_drake.systems.knn_policy import MakeKnnPolicy

    key = ("knn", spec.library, os.path.getmtime(spec.library), spec.encoders)
    if key not in _loaded:
        encoders = LoadEncoders(spec.encoders)
        _loaded[key] = (DemoLibrary.load(spec.library, encoders=encoders), encoders)
    library, encoders = _loaded[key]
    if spec.weights is not None:
        library = library.with_weights(spec.weights)
    return MakeKnnPolicy(library, encoders)


def RolloutScenario(scenario: Scenario, seed: int) -> Scenario:
    """The scenario of one rollout: its start pose randomized with `seed`."""
    s = copy.deepcopy(scenario)
    s.start.seed = int(seed)
    s.validate()
    return s


def RunRollout(scenario: Scenario, spec: PolicySpec, seed: int, *, meshcat=None) -> RolloutOutcome:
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
             processes: int | None = None, csv_path=None, replays_dir=None,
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
