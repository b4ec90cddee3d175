"""Closed-loop rollouts: N episodes from randomized start poses, judged by the success function.

Rollout i starts from the scenario's start pose randomized with seed K + i (the paper's domain
randomization of the robot's starting state), so the same K gives the same evaluation, and two
policies evaluated with the same K meet the same starts. Rollouts run on an execution backend
(`backends/`: worker processes here, or Ray actors on a cluster; each worker loads the policy's
files once, on a cluster from copies sent as bytes, and builds its diagram once per setting,
resetting it to each seed's start: `RolloutRunner`); their outcomes are those of a serial run
with the same seeds, whichever backend ran them, and a rollout whose worker died is run again.

The result: k/N successes with a 95% Wilson score interval, a CSV of outcomes, and on request
standalone Meshcat replays of one success and one failure (re-run serially: an episode is
deterministic given its seed).
"""

from __future__ import annotations

import csv
import io
import json
import time
import typing
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

from mimictouch_drake.backends.backend import CheckProcesses
from mimictouch_drake.backends.shipping import SpecFiles, WithFiles
from mimictouch_drake.files import WriteAtomically
from mimictouch_drake.policies.factory import MakePolicy, MakeResidual, PolicySpec
from mimictouch_drake.scenario import RolloutScenario, Scenario, ScenarioYaml
from mimictouch_drake.statistics import WilsonInterval
from mimictouch_drake.world import FIXTURES

if TYPE_CHECKING:
    from pydrake.geometry import Meshcat
    from pydrake.systems.framework import System

    from mimictouch_drake.backends.backend import Backend
    from mimictouch_drake.success import InsertionOutcome

RUN_FORMAT = "mimictouch_drake.rollouts"  # the .run.json beside an outcomes CSV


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
    # The residual's mean magnitude per step (0 without one): translation (m), rotation (rad).
    residual_translation_m: float = 0.0
    residual_rotation_rad: float = 0.0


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


def WriteRolloutDiagram(scenario: Scenario, spec: PolicySpec, seed: int, path: str | Path) -> None:
    """The Graphviz picture of the diagram of rollout `seed` (station + controller + policy)."""
    from mimictouch_drake.graphviz import WriteDiagramPicture
    from mimictouch_drake.simulation import MakeInsertionDiagram

    s = RolloutScenario(scenario, seed)
    WriteDiagramPicture(MakeInsertionDiagram(s, policy=MakePolicy(spec, s),
                                             residual=MakeResidual(spec, s)), path)


class RolloutRunner:
    """The rollouts of one policy in one setting on one diagram: the `InsertionEpisode` is built
    once, and each `Run(seed)` resets it to that seed's start (`InsertionEpisode.Reset`), so a
    worker builds its diagram once per setting. Outcomes are those of a new build for each seed,
    in whatever order the seeds run."""

    def __init__(self, scenario: Scenario, spec: PolicySpec, *, meshcat: Meshcat | None = None,
                 policy: System | None = None):
        """`policy`, when given, is used instead of the one `spec` names (e.g. the same kNN
        policy on a library that records its queries: `eval/knn_trace.py`)."""
        from mimictouch_drake.simulation import InsertionEpisode

        self.spec = spec
        policy = MakePolicy(spec, scenario) if policy is None else policy
        self.episode = InsertionEpisode(scenario, policy=policy,
                                        residual=MakeResidual(spec, scenario), meshcat=meshcat)
        self._fresh = True  # not yet run: it stands at the start of its scenario's seed
        controller = self.episode.diagram.GetSubsystemByName("controller")
        policy = controller.GetSubsystemByName("policy")
        # After each period these ports hold the choices of the step at its start.
        self._serials = ((policy.GetOutputPort("neighbor_serials"),
                          policy.GetMyContextFromRoot(self.episode.context))
                         if policy.HasOutputPort("neighbor_serials") else None)
        residual = controller.GetSubsystemByName("residual")
        self._residual = ((residual.get_output_port(0),
                           residual.GetMyContextFromRoot(self.episode.context))
                          if spec.kind == "residual" else None)

    def Run(self, seed: int, *, on_step: Callable[[], None] | None = None) -> RolloutOutcome:
        """One episode from the start drawn with `seed`, judged by `success.EvaluateInsertion`;
        `on_step()`, when given, is called after each policy period (e.g. to read a port)."""
        episode = self.episode
        if not (self._fresh and episode.scenario.start.seed == seed):
            episode.Reset(seed)
        self._fresh = False
        serials, residuals = [], []

        def read() -> None:
            if self._serials is not None:
                serials.append(int(self._serials[0].Eval(self._serials[1])[0]))
            if self._residual is not None:
                residuals.append(np.array(self._residual[0].Eval(self._residual[1])))
            if on_step is not None:
                on_step()

        reading = self._serials is not None or self._residual is not None or on_step is not None
        result = episode.run(on_step=read if reading else None)
        r = np.asarray(residuals).reshape(-1, 6)
        magnitudes = ((float(np.mean(np.linalg.norm(r[:, :3], axis=1))),
                       float(np.mean(np.linalg.norm(r[:, 3:], axis=1)))) if len(r) else (0.0, 0.0))
        o, s = result.outcome, episode.scenario
        reason = FailureReason(o, hole_radius=FIXTURES[s.fixture.name].hole_radius,
                               success_depth=s.fixture.success_depth,
                               max_actions=s.controller.max_actions)
        return RolloutOutcome(seed=int(seed), success=o.success, peg_depth_m=o.peg_depth_m,
                              lateral_offset_m=o.lateral_offset_m, in_grasp=o.in_grasp,
                              actions=o.actions, reason=reason, wall_time_s=result.wall_time_s,
                              serials=tuple(serials), residual_translation_m=magnitudes[0],
                              residual_rotation_rad=magnitudes[1])


def RunRollout(scenario: Scenario, spec: PolicySpec, seed: int, *,
               meshcat: Meshcat | None = None) -> RolloutOutcome:
    """One episode from the start drawn with `seed`, on a diagram built for it alone."""
    return RolloutRunner(RolloutScenario(scenario, seed), spec, meshcat=meshcat).Run(seed)


class _RolloutWorker:
    """A worker's state: the settings, the policy, and one RolloutRunner per setting, built at
    the setting's first rollout on this worker."""

    def __init__(self, scenarios: dict[str, Scenario], spec: PolicySpec):
        self.scenarios, self.spec = scenarios, spec
        self._runners: dict[str, RolloutRunner] = {}

    def Run(self, name: str, seed: int) -> RolloutOutcome:
        if name not in self._runners:
            from mimictouch_drake.backends.backend import KeepRandomState

            with KeepRandomState():  # building encoders may seed torch; the caller's RNG stays
                self._runners[name] = RolloutRunner(self.scenarios[name], self.spec)
        return self._runners[name].Run(seed)


def _rollout_worker(payload: tuple[dict[str, str], PolicySpec],
                    files: dict[str, str]) -> _RolloutWorker:
    scenario_yamls, spec = payload
    return _RolloutWorker({name: yaml_load_typed(schema=Scenario, data=text)
                           for name, text in scenario_yamls.items()}, WithFiles(spec, files))


def _rollout(state: _RolloutWorker, job: tuple[str, int]) -> tuple[str, RolloutOutcome]:
    name, seed = job
    return name, state.Run(name, seed)


@dataclass
class Evaluation:
    outcomes: list[RolloutOutcome]
    wall_time_s: float
    replays: dict = field(default_factory=dict)  # "success" / "failure" -> replay file
    retried: list[int] = field(default_factory=list)  # seeds run again after their worker died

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
        return OutcomesCsv(self.outcomes)


def OutcomesCsv(outcomes: list[RolloutOutcome]) -> str:
    """The outcomes as CSV text, one row per rollout (serials space-separated)."""
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=[f.name for f in fields(RolloutOutcome)])
    writer.writeheader()
    for o in outcomes:
        writer.writerow({**asdict(o), "serials": " ".join(map(str, o.serials))})
    return out.getvalue()


def ReadOutcomesCsv(path: str | Path) -> list[RolloutOutcome]:
    """The outcomes of a CSV that `OutcomesCsv` wrote; a malformed file is an error naming it."""
    path = Path(path)
    kinds = typing.get_type_hints(RolloutOutcome)
    outcomes = []
    try:
        with open(path, newline="") as f:
            for line, row in enumerate(csv.DictReader(f), start=2):
                values = {}
                for name, kind in kinds.items():
                    text = row.get(name)
                    if text is None:
                        raise ValueError(f"line {line}: no '{name}' column")
                    if kind is bool:
                        if text not in ("True", "False"):
                            raise ValueError(f"line {line}: {name}: expected True or False, "
                                             f"got {text!r}")
                        values[name] = text == "True"
                    elif name == "serials":
                        values[name] = tuple(int(x) for x in text.split())
                    else:
                        values[name] = kind(text)
                outcomes.append(RolloutOutcome(**values))
    except (ValueError, TypeError) as e:
        raise ValueError(f"{path}: not a rollout outcomes file ({e})") from None
    return outcomes


def _Fingerprint(path: Path) -> list:
    """[size, mtime] of a file."""
    stat = path.stat()
    return [stat.st_size, stat.st_mtime_ns]


# PolicySpec fields added after runs were journaled: left out of a run's identity while unset, so
# that those runs' rollouts are still reused.
_FIELDS_ADDED_LATER = ("mulsa",)


def _RunIdentity(scenario: Scenario, spec: PolicySpec) -> dict:
    """What must match for a run's finished rollouts to be reused: the scenario, the policy, and
    the files the policy reads (a rebuilt library or retrained encoders make another run; a
    rewritten file beside them that the policy does not read, such as the encoders' config.json,
    does not)."""
    policy = asdict(spec)
    for name in _FIELDS_ADDED_LATER:  # unset, as in the journals of runs from before they were
        if policy.get(name) is None:
            policy.pop(name, None)
    files = {v: _Fingerprint(Path(v)) for v in SpecFiles(spec).values() if Path(v).exists()}
    return {"format": RUN_FORMAT, "scenario": ScenarioYaml(scenario), "policy": policy,
            "files": files}


def _Journal(csv_path: Path) -> Path:
    """The file beside the CSV that names the run its rows belong to."""
    return csv_path.with_name(csv_path.name + ".run.json")


def _ResumeFrom(csv_path: Path, identity: dict, seeds: range) -> dict[int, RolloutOutcome]:
    """The finished rollouts of this run already in `csv_path` (by seed); {} for a new file.
    A file that belongs to another run (or to none) is refused, never overwritten."""
    if not csv_path.exists():
        return {}
    journal = _Journal(csv_path)
    if not journal.exists():
        raise ValueError(f"{csv_path} exists and was not written by an evaluation of this "
                         "policy and scenario; give another --csv, or remove it")
    try:
        saved = json.loads(journal.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{journal}: unreadable ({e}); remove it and {csv_path}") from None
    json_identity = json.loads(json.dumps(identity))
    different = sorted(k for k in json_identity if saved.get(k) != json_identity[k])
    if different:
        raise ValueError(f"{csv_path} holds the rollouts of another run (its {', '.join(different)} "
                         "differ); give another --csv, or remove it and its .run.json")
    return {o.seed: o for o in ReadOutcomesCsv(csv_path) if o.seed in seeds}


def _write_replay(scenario: Scenario, spec: PolicySpec, seed: int, path: Path) -> None:
    from pydrake.geometry import Meshcat

    meshcat = Meshcat()
    meshcat.StartRecording(set_visualizations_while_recording=False)
    RunRollout(scenario, spec, seed, meshcat=meshcat)
    meshcat.StopRecording()
    meshcat.PublishRecording()
    WriteAtomically(path, meshcat.StaticHtml().encode())


def Evaluate(scenario: Scenario, spec: PolicySpec, *, n: int, seed: int,
             processes: int | None = None, csv_path: str | Path | None = None,
             replays_dir: str | Path | None = None, progress: bool = True,
             backend: Backend | None = None) -> Evaluation:
    """Runs rollouts with seeds seed .. seed + n - 1 on `backend` (default: worker processes
    here) in `processes` workers (default: one per core, or per CPU of the Ray cluster, at most
    n; 1 on the local backend runs them here, serially). Writes replays of the first success
    and the first failure into `replays_dir` when given (here, serially).

    With `csv_path`, the outcomes are written there (atomically) as each rollout finishes, with
    a `.run.json` beside it naming the run, so an interrupted evaluation loses nothing: run it
    again with the same scenario and policy and only the missing seeds are run. A CSV that
    belongs to another run, or to none, is an error, never overwritten."""
    evaluation = EvaluateSettings({"": scenario}, spec, n=n, seed=seed, processes=processes,
                                  csv_paths={"": csv_path} if csv_path is not None else None,
                                  progress=progress, backend=backend)[""]
    if replays_dir is not None:
        for label, wanted in (("success", True), ("failure", False)):
            chosen = next((o for o in evaluation.outcomes if o.success == wanted), None)
            if chosen is not None:
                path = Path(replays_dir) / f"{label}_seed{chosen.seed}.html"
                _write_replay(scenario, spec, chosen.seed, path)
                evaluation.replays[label] = str(path)
    return evaluation


def EvaluateSettings(scenarios: Mapping[str, Scenario], spec: PolicySpec, *,
                     n: int | Mapping[str, int], seed: int, processes: int | None = None,
                     csv_paths: Mapping[str, str | Path] | None = None, progress: bool = True,
                     backend: Backend | None = None) -> dict[str, Evaluation]:
    """{name: Evaluation}: `Evaluate` of one policy in several settings ({name: scenario}, n
    rollouts each or n[name]) with one pool of workers for all of them, so the settings' rollouts
    run side by side (and a worker loads the policy's files once). Each setting with a file in
    `csv_paths` has its outcomes written there and resumes from it, as `Evaluate` does."""
    from tqdm import tqdm

    from mimictouch_drake.backends.local import LocalBackend

    spec.validate()
    counts = {name: n for name in scenarios} if isinstance(n, int) else dict(n)
    if set(counts) != set(scenarios):
        raise ValueError(f"n: expected a count for each of {sorted(scenarios)}, got "
                         f"{sorted(counts)}")
    for name, count in counts.items():
        if count <= 0:
            raise ValueError(f"n: the number of rollouts must be > 0, got {count}"
                             + (f" for {name}" if name else ""))
    if seed < 0:
        raise ValueError(f"seed: must be >= 0, got {seed}")
    CheckProcesses(processes)
    for scenario in scenarios.values():
        scenario.validate()
    backend = backend if backend is not None else LocalBackend()
    csv_paths = {name: Path(path) for name, path in (csv_paths or {}).items()}
    unknown = sorted(set(csv_paths) - set(scenarios))
    if unknown:
        raise ValueError(f"csv_paths: {unknown} are not among the settings {sorted(scenarios)}")
    seeds = {name: range(seed, seed + counts[name]) for name in scenarios}
    done: dict[str, dict[int, RolloutOutcome]] = {name: {} for name in scenarios}
    for name, path in csv_paths.items():
        identity = _RunIdentity(scenarios[name], spec)
        done[name] = _ResumeFrom(path, identity, seeds[name])
        WriteAtomically(_Journal(path), json.dumps(identity, indent=1).encode())
    todo = [(name, s) for name in scenarios for s in seeds[name] if s not in done[name]]
    start = time.perf_counter()
    retried: dict[str, list[int]] = {name: [] for name in scenarios}
    if todo:
        total = sum(counts.values())
        workers = backend.workers(processes, len(todo))
        bar = tqdm(total=total, initial=total - len(todo), desc=f"rollouts {spec.kind}",
                   unit="rollout", disable=not progress)
        try:
            with backend.pool(_rollout_worker,
                              ({name: yaml_dump_typed(s) for name, s in scenarios.items()}, spec),
                              files=SpecFiles(spec), workers=workers,
                              describe=lambda job: f"rollout seed {job[1]}"
                              + (f" of {job[0]}" if job[0] else "")) as pool:
                for _, (name, outcome) in pool.results(_rollout, todo):
                    done[name][outcome.seed] = outcome
                    if name in csv_paths:
                        WriteAtomically(csv_paths[name], OutcomesCsv(
                            sorted(done[name].values(), key=lambda o: o.seed)).encode())
                    bar.update(1)
                for r in pool.retries:
                    name, s = todo[r.index]
                    retried[name].append(s)
        finally:
            bar.close()
    wall = time.perf_counter() - start
    return {name: Evaluation([done[name][s] for s in seeds[name]], wall,
                             retried=sorted(set(retried[name])))
            for name in scenarios}
