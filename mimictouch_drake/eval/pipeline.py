"""The pipeline so far, on one scenario: human demonstrations -> encoders -> library -> closed loop.

Stages, each writing into one folder and skipped when its output is already there (so an
interrupted run resumes where it stopped):

1. `demos/`: the paper's human sets (`demos.collect.CollectPaperSets`): mixed-quality demos for
   representation learning, good ones for the library, held-out good ones for testing;
2. `encoders/`: the tactile (BYOL) and audio (BYOL-A) encoders trained on the representation set
   (resumed from their checkpoint);
3. `library.npz`: the kNN demonstration library of the library set;
4. the offline MSE on the noisy test set (`eval/offline.py`);
5. closed-loop rollouts of the kNN policy and, as the paper's baseline, of open-loop replay of
   the first library demo, from the same seeds (`rollouts_knn.csv`, `rollouts_openloop.csv`);
6. `report.md`: the numbers and the diagram's picture (`diagram.svg`).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from mimictouch_drake.files import WriteAtomically
from mimictouch_drake.scenario import Scenario

if TYPE_CHECKING:
    from mimictouch_drake.backends.backend import Backend

SETS = ("representation", "library", "test")


@dataclass(frozen=True)
class PipelineSize:
    """How big each stage is."""

    representation: int  # mixed-quality human demos for the encoders
    library: int  # good human demos in the library
    test: int  # held-out good human demos for the MSE
    epochs: int | None  # encoder training epochs (None: the profile's)
    rollouts: int  # closed-loop rollouts per policy


# The full run (<= 45 min on a 2-core machine) and the quick one (a few minutes).
FULL = PipelineSize(representation=40, library=20, test=10, epochs=None, rollouts=25)
QUICK = PipelineSize(representation=4, library=4, test=2, epochs=1, rollouts=4)


@dataclass
class PipelineResult:
    numbers: dict = field(default_factory=dict)
    stage_times_s: dict = field(default_factory=dict)
    skipped: list = field(default_factory=list)


def _demos(scenario, scenario_name, out: Path, size: PipelineSize, seed: int, result) -> dict:
    from mimictouch_drake.data.dataset import dataset_info
    from mimictouch_drake.demos.collect import CollectPaperSets

    folder = out / "demos"
    files = [folder / f"{name}.h5" for name in SETS]
    present = [f for f in files if f.exists()]
    if len(present) == len(files):
        result.skipped.append("demos")
    elif present:
        raise ValueError(f"{folder}: holds {[f.name for f in present]} but not all of "
                         f"{[f.name for f in files]} (an interrupted collection?); remove them to "
                         "collect the sets again")
    else:
        CollectPaperSets(scenario, scenario_name=scenario_name, out_dir=folder, seed=seed,
                         sizes={"representation": size.representation, "library": size.library,
                                "test": size.test})
    return {name: dataset_info(f) for name, f in zip(SETS, files)}


def _encoders(out: Path, size: PipelineSize, seed: int) -> str:
    """Trains (or, after an interruption, goes on training: `train_encoders` resumes from its
    checkpoint and trains nothing when every epoch is done) the cpu-profile encoders."""
    from mimictouch_drake.learning.training import train_encoders

    folder = out / "encoders"
    train_encoders(out / "demos" / "representation.h5", folder, profile="cpu", seed=seed,
                   epochs=size.epochs)
    return str(folder)


def _library(out: Path, encoders_dir: str, result):
    from mimictouch_drake.data.dataset import read_successful
    from mimictouch_drake.policies.factory import LoadEncoders
    from mimictouch_drake.policies.knn.library import DemoLibrary

    path = out / "library.npz"
    encoders = LoadEncoders(encoders_dir)
    if path.exists():
        result.skipped.append("library")
        return DemoLibrary.load(path, encoders=encoders), encoders, path
    _, good, _ = read_successful(out / "demos" / "library.h5")
    library = DemoLibrary.build(good, encoders, progress=True)
    library.save(path)
    return library, encoders, path


def _picture(scenario, spec, seed: int, out: Path) -> str:
    """The diagram's SVG, or its Graphviz text when the `dot` program is missing."""
    from mimictouch_drake.eval.rollouts import WriteRolloutDiagram

    try:
        WriteRolloutDiagram(scenario, spec, seed, out / "diagram.svg")
        return "diagram.svg"
    except RuntimeError:
        WriteRolloutDiagram(scenario, spec, seed, out / "diagram.dot")
        return "diagram.dot"


def _serials(evaluation, out: Path) -> dict | None:
    """The action-serial-number plot of the successful kNN rollouts (None without a success) and
    each one's trend (Spearman correlation of serial number with step)."""
    import numpy as np

    from mimictouch_drake.eval.serial_plot import TrendCorrelation, WriteSerialPlot

    sequences = [o.serials for o in evaluation.outcomes if o.success and o.serials]
    if not sequences:
        return None
    WriteSerialPlot(sequences, out / "action_serials.png", title="kNN from human demos")
    return {"plot": "action_serials.png",
            "trend_correlations": [None if np.isnan(c) else round(c, 3)
                                   for c in map(TrendCorrelation, sequences)]}


def RunPipeline(scenario: Scenario, *, scenario_name: str, out: Path | str, quick: bool = False,
                seed: int = 0, processes: int | None = None,
                backend: Backend | None = None) -> PipelineResult:
    from mimictouch_drake.data.dataset import read_successful
    from mimictouch_drake.eval.offline import offline_mse
    from mimictouch_drake.eval.rollouts import Evaluate
    from mimictouch_drake.policies.factory import PolicySpec

    size = QUICK if quick else FULL
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    result = PipelineResult()
    clock = time.perf_counter()

    def stage(name):
        nonlocal clock
        now = time.perf_counter()
        result.stage_times_s[name] = now - clock
        clock = now

    demos = _demos(scenario, scenario_name, out, size, seed, result)
    stage("demos")
    encoders_dir = _encoders(out, size, seed)
    stage("encoders")
    library, encoders, library_path = _library(out, encoders_dir, result)
    stage("library")
    mse = offline_mse(library, read_successful(out / "demos" / "test.h5")[1], encoders,
                      seed=seed)["library"]
    stage("offline_mse")
    specs = {"knn": PolicySpec("knn", library=str(library_path), encoders=encoders_dir),
             "openloop": PolicySpec("openloop", demo=str(out / "demos" / "library.h5"))}
    evaluations = {}
    for name, spec in specs.items():
        evaluations[name] = Evaluate(scenario, spec, n=size.rollouts, seed=seed,
                                     processes=processes, csv_path=out / f"rollouts_{name}.csv",
                                     backend=backend)
        stage(f"rollouts_{name}")
    picture = _picture(scenario, specs["knn"], seed, out)
    serials = _serials(evaluations["knn"], out)
    result.numbers = {
        "scenario": scenario_name, "quick": quick, "demos": demos,
        "library": {"keys": len(library), "trajectories": library.num_trajectories,
                    "k": library.k, "encoders": library.encoders_identity},
        "offline_mse": mse,
        "rollouts": {name: e.summary() for name, e in evaluations.items()}, "picture": picture,
        "action_serials": serials}
    stage("report")
    WriteAtomically(out / "report.md", PipelineReport(result).encode())
    WriteAtomically(out / "report.json", json.dumps(
        {**result.numbers, "stage_times_s": result.stage_times_s,
         "skipped": result.skipped}, indent=1).encode())
    return result


def PipelineReport(result: PipelineResult) -> str:
    n = result.numbers
    d = n["demos"]
    lines = [f"# MimicTouch pipeline on `{n['scenario']}`{' (quick)' if n['quick'] else ''}", "",
             "Simulated human tactile demonstrations, tactile and audio encoders trained on them, "
             "the kNN demonstration library, and the offline policy in closed loop on the robot "
             "(rollouts from randomized start poses, the same seeds for both policies).", "",
             "| Stage | Result |", "|---|---|"]
    for name in SETS:
        lines.append(f"| {name} demos | {d[name]['trajectories']} trajectories, "
                     f"{d[name]['samples']} samples, outcomes {d[name]['by_outcome']} |")
    lib = n["library"]
    lines += [f"| library | {lib['keys']} keys from {lib['trajectories']} trajectories, "
              f"k = {lib['k']}, encoders {lib['encoders'][:12]} |",
              f"| offline MSE (noisy test set) | {n['offline_mse']:.4f} |"]
    for name, label in (("knn", "kNN policy (T+A+pose)"), ("openloop", "open-loop replay")):
        r = n["rollouts"][name]
        lines.append(f"| {label} | {r['successes']}/{r['n']} successes "
                     f"({100 * r['success_rate']:.0f}%, 95% interval "
                     f"{100 * r['ci_low']:.0f}-{100 * r['ci_high']:.0f}%) |")
    lines += ["", "Wall time per stage (s): " + ", ".join(
        f"{k} {v:.0f}" for k, v in result.stage_times_s.items())
        + (f"; reused from an earlier run: {', '.join(result.skipped)}" if result.skipped else ""),
        "", "Every rollout: `rollouts_knn.csv`, `rollouts_openloop.csv`.", ""]
    serials = n.get("action_serials")
    if serials:
        lines += ["Action serial numbers of the successful kNN rollouts (which step of its "
                  "demonstration each chosen action was; a steady climb means the policy follows "
                  "the demonstrations in order). Trend per rollout (Spearman correlation with the "
                  "step): " + ", ".join("n/a" if c is None else f"{c:.2f}"
                                       for c in serials["trend_correlations"]) + ".",
                  "", f"![Action serial numbers]({serials['plot']})", ""]
    lines += [
        f"![The insertion diagram: station, controller, kNN policy]({n['picture']})", ""]
    return "\n".join(lines)
