"""The paper's experiments in one run (`mimictouch paper`): every stage that is missing in `out`,
then `report.md` with every table beside the paper's numbers.

Stages, in order, each writing into its own folder of `out` and marked done in `stages.json`
(with its wall time) when it finishes; a done stage is skipped on the next run, and an
interrupted one resumes from what its own steps kept (rollout CSVs, checkpoints):

1. `pipeline/`: `eval.pipeline.RunPipeline` (human demos, encoders, library, offline MSE,
   residual SAC, open-loop / kNN / kNN + residual rollouts on the scenario and the four Shifts);
2. `mulsa/`: MULSA trained on the pipeline's library (`TrainMulsaOnLibrary`), its offline MSE
   beside the kNN's and a constant mean action on the same noisy test copy (`offline_mse(...,
   others=...)`), and its closed loop from the pipeline's rollout seeds;
3. `sources/<source>/`: demos from each source (`demos.collect.Collect`, until N usable), its
   Table 1 throughput (`collection.json`), a kNN library with the pipeline's encoders, and
   rollouts from the same seeds for every source;
4. `sources/<source>/rl/` (stage `sources_rl`): the residual trained on each teleoperated
   source's kNN (`rl.training.TrainResidual`, the pipeline's budget, settings and reward) and
   `sources/learning_curves.png`, the three sources' curves on one plot (the human one is the
   pipeline's residual, `pipeline/rl/`: its library is of human demos);
5. `ablation/`: `eval.ablation.RunAblation` (none / T / A / T+A) with the pipeline's encoders;
6. `generalization/`: `eval.generalization.EvaluateGeneralization` with the rows open-loop (the
   first `openloop_demos` library demos, the setting's seeds split among them), kNN, kNN +
   residual and the scripted insertion told the true pose; `manifest.json` names every CSV;
7. `figures/`: `eval.paper_figures.WritePaperFigures` (the per-modality distances along a kNN
   rollout, the offline and residual parts of the actions, tactile frames and spectrograms per
   setting), from rollouts of its own.

`PaperReport(CollectNumbers(out))` renders report.md from those files alone, so a second run
renders the same tables. Every success cell is k/n with its 95% Wilson interval, recomputed from
the rollout CSVs (one row per rollout).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from mimictouch_drake import INSERTION_SCENARIOS
from mimictouch_drake.backends.backend import CheckProcesses
from mimictouch_drake.backends.local import LocalBackend
from mimictouch_drake.eval import pipeline as _pipeline
from mimictouch_drake.eval.pipeline import PipelineSize, SuccessCell
from mimictouch_drake.files import WriteAtomically
from mimictouch_drake.statistics import FisherExactP, WilsonInterval

if TYPE_CHECKING:
    from mimictouch_drake.backends.backend import Backend
    from mimictouch_drake.scenario import Scenario

STAGES = ("pipeline", "mulsa", "sources", "sources_rl", "ablation", "generalization", "figures")
SOURCES = ("human", "handguided", "spacemouse")
SOURCE_LABELS = {"human": "Human (MimicTouch)", "handguided": "Hand-guided (kinesthetic)",
                 "spacemouse": "SpaceMouse (teleoperation)"}
ABLATION = ("none", "T", "A", "T+A")
# The seeds of the per-source demos (apart from the pipeline's sets, which use 0 .. 200_000+).
SOURCE_SEED_OFFSET = 300_000

# The paper's numbers (section 4, Table 1, the ablation table, the MULSA comparison).
PAPER_MULSA = {"knn": {"mse": 0.21, "success": (10, 25)}, "mulsa": {"mse": 1.53, "success": (4, 25)}}
PAPER_TABLE_1 = {"human": {"per_hour": 104.0, "share": 0.83, "success": (10, 25)},
                 "handguided": {"per_hour": 44.0, "share": 0.59, "success": (7, 25)},
                 "spacemouse": {"per_hour": 19.0, "share": 0.38, "success": (3, 25)}}
PAPER_ABLATION = {"none": {"mse": 0.62, "success": (1, 25)}, "T": {"mse": 0.38, "success": (6, 25)},
                  "A": {"mse": 0.48, "success": (4, 25)}, "T+A": {"mse": 0.21, "success": (10, 25)}}

# The paper's RL fine-tuning figure: success after 2 hours of residual RL per source.
PAPER_RL_2H = {"human": (22, 25), "handguided": (15, 25), "spacemouse": (8, 25)}

# For the expected time, before anything of this run was measured: about 15 s of wall time per
# rollout on this 2-core machine (docs/results.md), and the pipeline's own measurement of its
# stages before the residual (21 min for 70 demos, the encoders and the library), i.e. about
# 18 s per demo with the encoders' share.
ASSUMED_ROLLOUT_S = 15.0
ASSUMED_DEMO_S = 18.0


@dataclass(frozen=True)
class PaperSize:
    """How big each stage is."""

    name: str  # "full" or "quick": a folder is run at one size only
    pipeline: PipelineSize
    mulsa_epochs: int | None  # None: MulsaConfig's
    source_demos: int  # usable demos collected from each source (the library)
    source_rollouts: int  # rollouts of each source's kNN, the same seeds for every source
    ablation_rollouts: int  # per modality setting
    openloop_demos: int  # the open-loop row of the generalization table replays this many demos
    generalization_n: int | None  # rollouts per column (None: the paper's counts)
    generalization_columns: tuple[str, ...] | None  # None: all of COLUMNS

    def asdict(self) -> dict:
        return asdict(self)


FULL = PaperSize("full", _pipeline.FULL, mulsa_epochs=None, source_demos=20, source_rollouts=25,
                 ablation_rollouts=25, openloop_demos=5, generalization_n=None,
                 generalization_columns=None)
QUICK = PaperSize(
    "quick", _pipeline.QUICK,  # the encoders' retrieval needs two test demos
    mulsa_epochs=1, source_demos=2, source_rollouts=1, ablation_rollouts=1, openloop_demos=2,
    generalization_n=1, generalization_columns=("Tilt 10", "Assem"))


def _GeneralizationColumns(size: PaperSize):
    from mimictouch_drake.eval.generalization import COLUMNS

    if size.generalization_columns is None:
        return COLUMNS
    return tuple(c for c in COLUMNS if c.name in size.generalization_columns)


def _ActionRollouts(size: PaperSize) -> int:
    """kNN + residual rollouts traced for the action-magnitude figure (the paper: three)."""
    return 3 if size.name == "full" else 1


def _RlSources(size: PaperSize) -> tuple[str, ...]:
    """The sources whose kNN gets a residual of its own in `sources_rl` (the human one's is the
    pipeline's); the quick size trains one, to show the stage runs."""
    return SOURCES[1:] if size.name == "full" else SOURCES[1:2]


def _FigureSettings(size: PaperSize) -> list:
    """(key, label, Setting) of the first setting of every simulated generalization column."""
    return [(c.settings[0].key, f"{c.name} ({c.settings[0].label})" if c.settings[0].label
             else c.name, c.settings[0])
            for c in _GeneralizationColumns(size) if c.not_simulated is None]


def RolloutCounts(size: PaperSize) -> dict[str, int]:
    """The rollouts (and RL evaluation episodes left out) each stage runs at this size."""
    from mimictouch_drake.eval.generalization import _Counts

    p = size.pipeline
    columns = [c for c in _GeneralizationColumns(size) if c.not_simulated is None]
    per_row = sum(_Counts(columns, size.generalization_n).values())
    return {"pipeline": 3 * (p.rollouts + 4 * p.shift_rollouts), "mulsa": p.rollouts,
            "sources": len(SOURCES) * size.source_rollouts,
            "ablation": len(ABLATION) * size.ablation_rollouts, "generalization": 4 * per_row,
            "figures": 1 + len(_FigureSettings(size)) + _ActionRollouts(size)}


def ExpectedSeconds(size: PaperSize, *, workers: int, rollout_s: float = ASSUMED_ROLLOUT_S,
                    demo_s: float = ASSUMED_DEMO_S) -> dict[str, float]:
    """Each stage's expected wall time: its rollouts at `rollout_s` over `workers`, its demos at
    `demo_s` each (the sources' up to 2 attempts per usable demo, serially), the residual's
    hours (or episodes as rollouts)."""
    counts = RolloutCounts(size)
    p = size.pipeline
    w = max(1, workers)
    rl = p.rl_hours * 3600 if p.rl_hours is not None else (
        (p.rl_episodes or 0) + p.rl_training.get("eval_episodes", 10) * 2) * rollout_s / w
    return {"pipeline": (p.representation + p.library + p.test) * demo_s + rl
            + counts["pipeline"] * rollout_s / w,
            "sources_rl": len(_RlSources(size)) * rl,
            "mulsa": counts["mulsa"] * rollout_s / w + 60.0,
            "sources": len(SOURCES) * 2 * size.source_demos * demo_s
            + counts["sources"] * rollout_s / w,
            "ablation": counts["ablation"] * rollout_s / w,
            "generalization": counts["generalization"] * rollout_s / w,
            "figures": counts["figures"] * rollout_s}  # serial: traced in this process


def MeasuredRolloutSeconds(out: Path) -> float | None:
    """The mean wall time of the rollouts already in `out` (None: none yet)."""
    from mimictouch_drake.eval.rollouts import ReadOutcomesCsv

    times = []
    for path in Path(out).rglob("*.csv"):
        try:
            times += [o.wall_time_s for o in ReadOutcomesCsv(path) if o.wall_time_s > 0]
        except ValueError:
            continue  # not a rollout file (ablation.csv)
    return sum(times) / len(times) if times else None


# ----------------------------------------------------------------------------------- stages


@dataclass
class _Context:
    scenario: Scenario
    scenario_name: str
    out: Path
    size: PaperSize
    seed: int
    processes: int | None
    backend: Backend | None
    scenario_file: Path | str

    @property
    def pipe(self) -> Path:
        return self.out / "pipeline"

    @property
    def encoders(self) -> str:
        return str(self.pipe / "encoders")

    @property
    def library(self) -> str:
        return str(self.pipe / "library.npz")


def _stage_pipeline(c: _Context) -> None:
    from mimictouch_drake.eval.pipeline import RunPipeline

    RunPipeline(c.scenario, scenario_name=c.scenario_name, out=c.pipe,
                quick=c.size.name == "quick", seed=c.seed, processes=c.processes,
                scenario_file=c.scenario_file, backend=c.backend, size=c.size.pipeline)


def _stage_mulsa(c: _Context) -> None:
    from mimictouch_drake.data.dataset import read_successful
    from mimictouch_drake.eval.offline import ConstantAction, offline_mse
    from mimictouch_drake.eval.rollouts import Evaluate
    from mimictouch_drake.policies.factory import LoadEncoders, PolicySpec
    from mimictouch_drake.policies.knn.library import DemoLibrary
    from mimictouch_drake.policies.mulsa.training import TrainMulsaOnLibrary

    folder = c.out / "mulsa"
    encoders = LoadEncoders(c.encoders)
    library = DemoLibrary.load(c.library, encoders=encoders)
    predictor, report = TrainMulsaOnLibrary(library, folder / "model", epochs=c.size.mulsa_epochs,
                                            seed=c.seed)
    mse = offline_mse(library, read_successful(c.pipe / "demos" / "test.h5")[1], encoders,
                      others={"mean action": ConstantAction(library.actions.mean(axis=0)),
                              "mulsa": predictor}, seed=c.seed)
    WriteAtomically(folder / "offline.json", json.dumps(
        {"knn_mse": mse["library"], "mulsa_mse": mse["mulsa"],
         "mean_action_mse": mse["mean action"], "noise_seed": c.seed,
         "training": {"epochs": report.epochs, "first_loss": report.first_loss,
                      "loss": report.loss}}, indent=1).encode())
    Evaluate(c.scenario, PolicySpec("mulsa", mulsa=str(folder / "model"), encoders=c.encoders),
             n=c.size.pipeline.rollouts, seed=c.seed, processes=c.processes,
             csv_path=folder / "rollouts_mulsa.csv", backend=c.backend)


def AtRate(scenario: Scenario, rate_hz: float) -> Scenario:
    """`scenario` with its policy acting at `rate_hz` (a library's demonstration rate: the
    teleoperated sources record at 5 Hz, and a kNN replays one demo step per action) and the same
    time budget (controller.max_actions scaled); itself when the rate is already that."""
    import copy

    c = scenario.controller
    if abs(c.policy_rate - rate_hz) <= 1e-9 * rate_hz:
        return scenario
    s = copy.deepcopy(scenario)
    s.controller.max_actions = max(1, int(round(c.max_actions * rate_hz / c.policy_rate)))
    s.controller.policy_rate = float(rate_hz)
    s.validate()
    return s


def _stage_sources(c: _Context) -> None:
    from mimictouch_drake.data.dataset import read_successful
    from mimictouch_drake.demos.collect import Collect
    from mimictouch_drake.eval.rollouts import Evaluate
    from mimictouch_drake.policies.factory import LoadEncoders, PolicySpec
    from mimictouch_drake.policies.knn.library import DemoLibrary

    encoders = LoadEncoders(c.encoders)
    for source in SOURCES:
        folder = c.out / "sources" / source
        folder.mkdir(parents=True, exist_ok=True)
        demos, report_path = folder / "demos.h5", folder / "collection.json"
        if not report_path.exists():
            # a collection is kept only whole (its throughput counts every attempt)
            partial = folder / "demos.partial.h5"
            partial.unlink(missing_ok=True)
            report = Collect(source, c.scenario, scenario_name=c.scenario_name,
                             n=c.size.source_demos, seed=c.seed + SOURCE_SEED_OFFSET,
                             out=partial, usable_only=True)
            if partial.exists():
                partial.replace(demos)
            WriteAtomically(report_path, json.dumps(report.asdict(), indent=1).encode())
        if not demos.exists():
            continue  # no usable demo: no library (the report says so)
        library_path = folder / "library.npz"
        if not library_path.exists():
            try:
                _, good, _ = read_successful(demos)
            except ValueError:
                continue  # usable demos, none labelled a success: no library (the report says so)
            DemoLibrary.build(good, encoders, progress=True).save(library_path)
        Evaluate(AtRate(c.scenario, DemoLibrary.load(library_path).rate_hz),
                 PolicySpec("knn", library=str(library_path), encoders=c.encoders),
                 n=c.size.source_rollouts, seed=c.seed, processes=c.processes,
                 csv_path=folder / "rollouts_knn.csv", backend=c.backend)


def _CurvePath(out: Path, source: str) -> Path:
    """The residual learning curve of `source`'s kNN: the pipeline's own for the human demos."""
    rl = out / "pipeline" / "rl" if source == "human" else out / "sources" / source / "rl"
    return rl / "learning_curve.csv"


def _stage_sources_rl(c: _Context) -> None:
    from mimictouch_drake.eval.paper_figures import WriteSourceCurves
    from mimictouch_drake.policies.knn.library import DemoLibrary
    from mimictouch_drake.rl.training import TrainingConfig, TrainResidual

    p = c.size.pipeline
    for source in _RlSources(c.size):
        folder = c.out / "sources" / source
        library_path = folder / "library.npz"
        if not library_path.exists():
            continue  # no usable demo, no library: no curve (the report's Table 1 says why)
        TrainResidual(AtRate(c.scenario, DemoLibrary.load(library_path).rate_hz),
                      encoders=c.encoders, library=str(library_path),
                      scenario_name=c.scenario_name, out=folder / "rl", episodes=p.rl_episodes,
                      hours=p.rl_hours, config=TrainingConfig(seed=c.seed, **p.rl_training),
                      reward=_pipeline.RL_REWARD, processes=c.processes, backend=c.backend)
    curves = {SOURCE_LABELS[s]: _CurvePath(c.out, s) for s in ("human",) + _RlSources(c.size)}
    WriteSourceCurves({label: path for label, path in curves.items() if path.exists()},
                      c.out / "sources" / "learning_curves.png")


def _stage_ablation(c: _Context) -> None:
    from mimictouch_drake.eval.ablation import RunAblation

    RunAblation(c.scenario, scenario_name=c.scenario_name, library=c.library,
                encoders=c.encoders, test=str(c.pipe / "demos" / "test.h5"),
                n=c.size.ablation_rollouts, seed=c.seed, out_dir=c.out / "ablation",
                processes=c.processes, settings=ABLATION, backend=c.backend)


def _stage_generalization(c: _Context) -> None:
    from mimictouch_drake.data.dataset import read_successful
    from mimictouch_drake.eval.generalization import EvaluateGeneralization
    from mimictouch_drake.policies.factory import PolicySpec

    demos = c.pipe / "demos" / "library.h5"
    ids = list(read_successful(demos)[0])[:c.size.openloop_demos]
    if not ids:
        raise ValueError(f"{demos}: no successful demo for the open-loop row")
    policies = {
        "openloop": [PolicySpec("openloop", demo=str(demos), demo_index=int(i)) for i in ids],
        "knn": PolicySpec("knn", library=c.library, encoders=c.encoders),
        "residual": PolicySpec("residual", residual=str(c.pipe / "rl"), library=c.library,
                               encoders=c.encoders),
        "scripted": PolicySpec("scripted")}
    folder = c.out / "generalization"
    columns = [col.name for col in _GeneralizationColumns(c.size)]
    results = EvaluateGeneralization(policies, out=folder, seed=c.seed,
                                     n_per_column=c.size.generalization_n,
                                     processes=c.processes, backend=c.backend, columns=columns,
                                     scenario_file=c.scenario_file, progress=True)
    WriteAtomically(folder / "manifest.json", json.dumps(
        {"columns": columns, "seed": c.seed, "openloop_demos": [int(i) for i in ids],
         "csv": {policy: {key: [p.name for p in paths] for key, paths in by_key.items()}
                 for policy, by_key in results.csv_paths.items()}}, indent=1).encode())


def _stage_figures(c: _Context) -> None:
    from mimictouch_drake.eval.paper_figures import WritePaperFigures
    from mimictouch_drake.eval.rollouts import ReadOutcomesCsv
    from mimictouch_drake.scenario import LoadScenario

    settings = [(key, label, LoadScenario(filename=c.scenario_file,
                                          scenario_name=s.scenario_name,
                                          scenario_text=s.scenario_text))
                for key, label, s in _FigureSettings(c.size)]
    WritePaperFigures(c.scenario, scenario_name=c.scenario_name, out=c.out / "figures",
                      library=c.library, encoders=c.encoders,
                      demos=c.pipe / "demos" / "library.h5", residual=c.pipe / "rl",
                      residual_outcomes=ReadOutcomesCsv(c.pipe / "rollouts_residual.csv"),
                      settings=settings, seed=c.seed, action_rollouts=_ActionRollouts(c.size))


_RUN = {"pipeline": _stage_pipeline, "mulsa": _stage_mulsa, "sources": _stage_sources,
        "sources_rl": _stage_sources_rl,
        "ablation": _stage_ablation, "generalization": _stage_generalization,
        "figures": _stage_figures}


@dataclass
class PaperResult:
    stage_times_s: dict = field(default_factory=dict)  # this run's, stages it ran
    skipped: list = field(default_factory=list)
    expected_s: dict = field(default_factory=dict)
    numbers: dict = field(default_factory=dict)


def RunPaper(scenario: Scenario, *, scenario_name: str, out: Path | str,
             size: PaperSize = FULL, seed: int = 0, processes: int | None = None,
             backend: Backend | None = None, scenario_file: Path | str = INSERTION_SCENARIOS,
             say: Callable[[str], object] = print) -> PaperResult:
    """Runs the stages missing in `out` (module docstring), says each one's expected and
    measured time through `say`, and writes report.md and report.json."""
    if not isinstance(size, PaperSize):
        raise ValueError(f"size: expected a PaperSize (paper.FULL or paper.QUICK), got {size!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed: must be an integer >= 0, got {seed!r}")
    CheckProcesses(processes)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out}: exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    identity = {"size": size.asdict(), "seed": seed, "scenario_name": scenario_name}
    id_path = out / "run.json"
    if id_path.exists():
        before = json.loads(id_path.read_text())
        if before != json.loads(json.dumps(identity)):
            raise ValueError(
                f"{out}: holds a paper run of size '{before['size']['name']}', seed "
                f"{before['seed']}, scenario {before['scenario_name']}; this one is size "
                f"'{size.name}', seed {seed}, scenario {scenario_name}: use another --out (or "
                "remove that folder)")
    else:
        WriteAtomically(id_path, json.dumps(identity, indent=1).encode())
    stages_path = out / "stages.json"
    done = json.loads(stages_path.read_text()) if stages_path.exists() else {}
    partial_path = out / "stages_tried.json"  # wall time spent in each stage, tries included
    partial = json.loads(partial_path.read_text()) if partial_path.exists() else {}
    workers = processes or (backend if backend is not None else LocalBackend()).default_workers()
    measured = MeasuredRolloutSeconds(out)
    expected = ExpectedSeconds(size, workers=workers,
                               rollout_s=measured or ASSUMED_ROLLOUT_S)
    result = PaperResult(expected_s=expected)
    todo = [s for s in STAGES if s not in done]
    left = sum(expected[s] for s in todo)
    say(f"paper ({size.name}): {len(todo)} of {len(STAGES)} stages to run"
        + (f" ({', '.join(s for s in STAGES if s in done)} done before)" if done else "")
        + ("; nothing to run" if not todo else
           f"; expected about {_Duration(left)} on {workers} worker(s), at "
        f"{measured or ASSUMED_ROLLOUT_S:.0f} s per rollout "
        f"({'measured here' if measured else 'assumed'}): "
        + ", ".join(f"{s} {_Duration(expected[s])}" for s in todo)))
    context = _Context(scenario, scenario_name, out, size, seed, processes, backend,
                       scenario_file)
    for k, name in enumerate(STAGES, start=1):
        if name in done:
            result.skipped.append(name)
            say(f"[{k}/{len(STAGES)}] {name}: done before ({_Duration(done[name]['wall_time_s'])}), "
                "reused")
            continue
        say(f"[{k}/{len(STAGES)}] {name}: expected about {_Duration(expected[name])}")
        start = time.perf_counter()
        try:
            _RUN[name](context)
        finally:
            # the time of an interrupted try counts toward the stage's wall time
            spent = partial.get(name, 0.0) + time.perf_counter() - start
            partial[name] = spent
            WriteAtomically(partial_path, json.dumps(partial, indent=1).encode())
        wall = spent
        result.stage_times_s[name] = wall
        done[name] = {"wall_time_s": wall, "finished": time.strftime("%Y-%m-%d %H:%M:%S %Z")}
        WriteAtomically(stages_path, json.dumps(done, indent=1).encode())
        say(f"[{k}/{len(STAGES)}] {name}: done in {_Duration(wall)}")
    result.numbers = CollectNumbers(out)
    WriteAtomically(out / "report.md", PaperReport(result.numbers).encode())
    WriteAtomically(out / "report.json", json.dumps(result.numbers, indent=1).encode())
    return result


def _Duration(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


# ---------------------------------------------------------------------------- the numbers


def _Cell(path: Path) -> dict | None:
    """k/n and the Wilson interval of one rollout CSV (None: no such file)."""
    from mimictouch_drake.eval.rollouts import ReadOutcomesCsv

    if not path.exists():
        return None
    outcomes = ReadOutcomesCsv(path)
    return _Summary(sum(o.success for o in outcomes), len(outcomes))


def _Summary(k: int, n: int) -> dict | None:
    if n == 0:
        return None
    low, high = WilsonInterval(k, n)
    return {"successes": k, "n": n, "success_rate": k / n, "ci_low": low, "ci_high": high}


def _Json(path: Path) -> dict | None:
    return json.loads(path.read_text()) if path.exists() else None


def CollectNumbers(out: Path | str) -> dict:
    """Every number the report prints, read from the stages' files in `out` (a stage not run
    gives None)."""
    import csv

    from mimictouch_drake.eval.paper_figures import ReadCurve

    out = Path(out)
    pipe = out / "pipeline"
    run = _Json(out / "run.json") or {}
    n: dict = {"run": run, "stages": _Json(out / "stages.json") or {}}
    report = _Json(pipe / "report.json")
    n["pipeline"] = None if report is None else {
        "scenario": report["scenario"], "offline_mse": report["offline_mse"],
        "rollouts": {p: _Cell(pipe / f"rollouts_{p}.csv") for p in _pipeline.POLICIES},
        "shifts": {p: {d: _Cell(pipe / f"rollouts_{p}_shift{d}.csv")
                       for d in report["shifts"][p]} for p in _pipeline.POLICIES},
        "residual_sac": report["residual_sac"],
        "residual_magnitude": report["residual_magnitude"],
        "figures": [f for f in ("pipeline/rl/learning_curve.png", "pipeline/action_serials.png")
                    if (out / f).exists()]}
    mulsa = _Json(out / "mulsa" / "offline.json")
    n["mulsa"] = None if mulsa is None else {
        **mulsa, "mulsa_success": _Cell(out / "mulsa" / "rollouts_mulsa.csv"),
        "knn_success": _Cell(pipe / "rollouts_knn.csv"),
        "figures": [f for f in ("mulsa/model/training_curve.png",) if (out / f).exists()]}
    sources = {}
    for source in SOURCES:
        collection = _Json(out / "sources" / source / "collection.json")
        if collection is not None:
            sources[source] = {"collection": collection,
                               "success": _Cell(out / "sources" / source / "rollouts_knn.csv")}
    n["sources"] = sources or None
    curves = {s: ReadCurve(_CurvePath(out, s)) for s in SOURCES if _CurvePath(out, s).exists()}
    n["sources_rl"] = None if "sources_rl" not in n["stages"] else {
        "last": {s: rows[-1] for s, rows in curves.items() if rows},
        "figure": "sources/learning_curves.png"}
    ablation_csv = out / "ablation" / "ablation.csv"
    if ablation_csv.exists():
        with open(ablation_csv, newline="") as f:
            mse = {row["modality"]: float(row["mse"]) for row in csv.DictReader(f)}
        n["ablation"] = {m: {"mse": mse.get(m), "success": _Cell(
            out / "ablation" / f"rollouts_{m.replace('+', '')}.csv")} for m in ABLATION}
    else:
        n["ablation"] = None
    n["generalization"] = _GeneralizationNumbers(out / "generalization")
    n["figures"] = _Json(out / "figures" / "figures.json")
    return n


def _GeneralizationNumbers(folder: Path) -> dict | None:
    from mimictouch_drake.eval.generalization import (COLUMNS, GeneralizationResults,
                                                      GeneralizationTable)
    from mimictouch_drake.eval.rollouts import Evaluation, ReadOutcomesCsv

    manifest = _Json(folder / "manifest.json")
    if manifest is None:
        return None
    columns = tuple(c for c in COLUMNS if c.name in manifest["columns"])
    evaluations = {policy: {key: Evaluation([o for name in names
                                             for o in ReadOutcomesCsv(folder / name)], 0.0)
                            for key, names in by_key.items()}
                   for policy, by_key in manifest["csv"].items()}
    results = GeneralizationResults(columns, evaluations, seed=manifest["seed"])
    cells = {policy: {c.name: results.cell(policy, c.name) for c in columns}
             for policy in evaluations}
    p = {c.name: FisherExactP(cells["residual"][c.name]["successes"],
                              cells["residual"][c.name]["n"],
                              cells["openloop"][c.name]["successes"],
                              cells["openloop"][c.name]["n"])
         for c in columns if c.not_simulated is None
         and "residual" in cells and "openloop" in cells}
    return {"table": GeneralizationTable(results), "cells": cells,
            "residual_vs_openloop_p": p, "openloop_demos": manifest["openloop_demos"],
            "columns": [c.name for c in columns],
            "not_run": [c.name for c in COLUMNS if c.name not in manifest["columns"]]}


# ---------------------------------------------------------------------------- the report


def _Paper(k_n) -> str:
    k, n = k_n
    return f"{k}/{n} ({100 * k / n:.0f}%)"


def _Ours(summary: dict | None) -> str:
    return "not run" if summary is None else SuccessCell(summary)


def _P(a: dict | None, b: dict | None) -> str:
    if a is None or b is None:
        return "-"
    return f"{FisherExactP(a['successes'], a['n'], b['successes'], b['n']):.3g}"


def _Mse(value) -> str:
    return "not run" if value is None else f"{value:.3f}"


def PaperReport(n: Mapping) -> str:
    """report.md from `CollectNumbers`' numbers."""
    run = n.get("run") or {}
    size = (run.get("size") or {}).get("name", "?")
    lines = [f"# The MimicTouch paper's experiments, reproduced ({size} size)", "",
             f"Scenario `{run.get('scenario_name', '?')}`, seed {run.get('seed', '?')}. Every "
             "success cell is k/n (rate, 95% Wilson interval) computed from the rollout CSVs "
             "beside this report (one row per rollout); the paper's number is beside ours. "
             "Fisher's exact p is one-sided (the first named better than the second).", ""]
    if size == "quick":
        lines += ["**Quick size**: toy numbers of demos, epochs and rollouts; they show that "
                  "every stage runs, not what the method achieves.", ""]
    # stage times
    stages = n.get("stages") or {}
    lines += ["## Stages", "", "| Stage | Wall time | Finished |", "|---|---|---|"]
    for s in STAGES:
        info = stages.get(s)
        lines.append(f"| {s} | " + (f"{info['wall_time_s']:.0f} s | {info['finished']} |"
                                    if info else "not run | - |"))
    lines.append("")
    # pipeline
    p = n.get("pipeline")
    lines += ["## The pipeline (`pipeline/report.md`)", ""]
    if p is None:
        lines += ["not run", ""]
    else:
        directions = list(next(iter(p["shifts"].values())))
        lines += [f"Offline MSE of the kNN (noisy test set): {p['offline_mse']:.3f}.", "",
                  "| Policy | " + " | ".join([p["scenario"]] + [f"Shift {d}" for d in directions])
                  + " |", "|---" * (2 + len(directions)) + "|"]
        for name, label in _pipeline.POLICIES.items():
            lines.append(f"| {label} | " + " | ".join(
                [_Ours(p["rollouts"][name])] + [_Ours(p["shifts"][name][d]) for d in directions])
                + " |")
        m = p["residual_magnitude"]
        lines += ["", f"kNN + residual against the kNN alone on `{p['scenario']}`: Fisher's p = "
                  f"{_P(p['rollouts']['residual'], p['rollouts']['knn'])}. The residual's mean "
                  f"magnitude per step: {1000 * m['translation_m']:.2f} mm, "
                  f"{math.degrees(m['rotation_rad']):.2f} degrees.", ""]
        lines += [f"![{f}]({f})" for f in p["figures"]] + [""]
    # MULSA
    mu = n.get("mulsa")
    lines += ["## MULSA against the kNN (section 4)", ""]
    if mu is None:
        lines += ["not run", ""]
    else:
        lines += ["| Policy | Offline MSE | paper | Success | paper |", "|---|---|---|---|---|",
                  f"| kNN (T+A+pose) | {_Mse(mu['knn_mse'])} | {PAPER_MULSA['knn']['mse']} | "
                  f"{_Ours(mu['knn_success'])} | {_Paper(PAPER_MULSA['knn']['success'])} |",
                  f"| MULSA | {_Mse(mu['mulsa_mse'])} | {PAPER_MULSA['mulsa']['mse']} | "
                  f"{_Ours(mu['mulsa_success'])} | {_Paper(PAPER_MULSA['mulsa']['success'])} |",
                  f"| Constant mean action | {_Mse(mu['mean_action_mse'])} | - | - | - |", "",
                  f"kNN against MULSA: Fisher's p = {_P(mu['knn_success'], mu['mulsa_success'])} "
                  f"(paper's counts: {FisherExactP(10, 25, 4, 25):.3g}). MULSA trained "
                  f"{mu['training']['epochs']} epoch(s), training MSE "
                  f"{mu['training']['first_loss']:.4f} -> {mu['training']['loss']:.4f}; the "
                  "same noisy test copy for all three; closed loop from the pipeline's seeds.", ""]
        lines += [f"![{f}]({f})" for f in mu["figures"]] + [""]
    # Table 1
    src = n.get("sources")
    lines += ["## Demonstration sources (Table 1, and kNN success per source)", ""]
    if src is None:
        lines += ["not run", ""]
    else:
        lines += ["| Source | Usable per hour | paper | Usable share | paper | kNN success | "
                  "paper |", "|---|---|---|---|---|---|---|"]
        for s in SOURCES:
            if s not in src:
                lines.append(f"| {SOURCE_LABELS[s]} | not run | | | | | |")
                continue
            c, paper = src[s]["collection"], PAPER_TABLE_1[s]
            lines.append(
                f"| {SOURCE_LABELS[s]} | {c['traj_per_hour']:.0f} | {paper['per_hour']:.0f} | "
                f"{c['usable']}/{c['n']} ({100 * c['usable_share']:.0f}%) | "
                f"{100 * paper['share']:.0f}% | "
                + (_Ours(src[s]["success"]) if c["usable"] else "no usable demo: no library")
                + f" | {_Paper(paper['success'])} |")
        pairs = [("human", "handguided"), ("human", "spacemouse"), ("handguided", "spacemouse")]
        lines += ["", "Fisher's p of kNN success: " + "; ".join(
            f"{a} > {b}: {_P((src.get(a) or {}).get('success'), (src.get(b) or {}).get('success'))}"
            for a, b in pairs) + ". Throughput in simulated time: each attempt's demo plus the "
            "source's reset (demos/collect.py); demos collected until the usable number, every "
            "attempt counted. Each source's kNN acts at its demonstrations' rate (the "
            "teleoperated ones record at 5 Hz, the human ones are aligned to 15 Hz) with the "
            "same time budget per rollout.", ""]
    rl = n.get("sources_rl")
    lines += ["### Residual RL per source (the paper's fine-tuning figure)", ""]
    if rl is None:
        lines += ["not run", ""]
    else:
        lines += ["| Source | Last evaluation of kNN + residual | after | kNN alone there | "
                  "paper, after 2 h |", "|---|---|---|---|---|"]
        for s in SOURCES:
            r = rl["last"].get(s)
            lines.append(
                f"| {SOURCE_LABELS[s]} | " + ("not run | | |" if r is None else
                f"{_Ours(_Summary(int(r['successes']), int(r['n'])))} | "
                f"{r['wall_hours']:.2f} h, {int(r['episodes'])} episodes | "
                f"{100 * r['knn_success_rate']:.0f}% |") + f" {_Paper(PAPER_RL_2H[s])} |")
        lines += ["", "The human source's residual is the pipeline's (`pipeline/rl/`, its "
                  "library of human demos); the teleoperated ones are trained the same way on "
                  "their own kNN libraries (`sources/<source>/rl/`), all evaluated on the same "
                  "held-out seeds.", "", f"![RL fine-tuning per source]({rl['figure']})", ""]
    # ablation
    ab = n.get("ablation")
    lines += ["## Modality ablation (trained encoders)", ""]
    if ab is None:
        lines += ["not run", ""]
    else:
        lines += ["| Modality | Offline MSE | paper | Success | paper | Fisher's p, T+A > this |",
                  "|---|---|---|---|---|---|"]
        for m in ABLATION:
            lines.append(f"| {m} | {_Mse(ab[m]['mse'])} | {PAPER_ABLATION[m]['mse']} | "
                         f"{_Ours(ab[m]['success'])} | {_Paper(PAPER_ABLATION[m]['success'])} | "
                         + ("-" if m == "T+A" else _P(ab["T+A"]["success"], ab[m]["success"]))
                         + " |")
        lines.append("")
    # generalization
    g = n.get("generalization")
    lines += ["## Generalization (Table 2)", ""]
    if g is None:
        lines += ["not run", ""]
    else:
        lines += [f"Open-loop row: replays of library demos {g['openloop_demos']}, the setting's "
                  "seeds split among them.", "", g["table"].rstrip(), "",
                  "MimicTouch against open-loop, Fisher's p: " + "; ".join(
                      f"{k} {v:.3g}" for k, v in g["residual_vs_openloop_p"].items()) + "."]
        if g["not_run"]:
            lines.append(f"Columns not run at this size: {', '.join(g['not_run'])}.")
        lines.append("")
    lines += ["## Figures", ""]
    figures = n.get("figures") or []
    if not figures:
        lines += ["not run", ""]
    for f in figures:
        lines += [f"{f['caption']}:", "", f"![{f['caption']}](figures/{f['file']})", ""]
    return "\n".join(lines)
