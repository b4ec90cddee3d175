"""The pipeline so far, on one scenario: human demonstrations -> encoders -> library -> closed loop,
with randomly initialized encoders of the same profile beside the trained ones.

Stages, each writing into one folder and skipped when its output is already there (so an
interrupted run resumes where it stopped):

1. `demos/`: the paper's human sets (`demos.collect.CollectPaperSets`): mixed-quality demos for
   representation learning, good ones for the library, held-out good ones for testing;
2. `encoders/`: the tactile (BYOL) and audio (BYOL-A) encoders trained on the representation set
   (resumed from their checkpoint);
3. `encoder_retrieval.json`: contact-phase retrieval on the held-out test demos
   (`eval/encoder_eval.evaluate_encoders`) by the trained encoders and by random ones of the same
   profile (seed `RANDOM_ENCODERS_SEED`), for touch and for sound;
4. `library.npz`: the kNN demonstration library of the library set, and `library_random.npz`: the
   same demos keyed by the random encoders;
5. the offline MSE on the noisy test set (`eval/offline.py`);
6. `rl/`: the residual policy trained online with SAC on top of the frozen kNN policy
   (`rl.training.TrainResidual`: checkpoint, residual.pt, learning curve; resumed);
7. closed-loop rollouts from the same seeds of open-loop replay of the first library demo (the
   paper's baseline), the kNN policy, the kNN policy of the random-encoder library and kNN +
   residual (MimicTouch), on the scenario itself (`rollouts_<policy>.csv`) and zero-shot on the
   paper's four Shift directions (`rollouts_<policy>_shift<direction>.csv`), each resumed from its
   CSV;
8. `report.md`: the numbers side by side, trained against random encoders, the learning curve and
   the diagram's picture.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from mimictouch_drake import INSERTION_SCENARIOS
from mimictouch_drake.files import ReadJsonObject, WriteAtomically
from mimictouch_drake.scenario import LoadScenario, Scenario
from mimictouch_drake.world import SHIFT_SCENARIOS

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
    rollouts: int  # closed-loop rollouts per policy on the scenario itself
    shift_rollouts: int  # closed-loop rollouts per policy in each Shift direction
    rl_episodes: int | None  # residual SAC's budget in training episodes (None: no limit) ...
    rl_hours: float | None  # ... and in wall-clock hours (None: no limit)
    rl_training: dict = field(default_factory=dict)  # rl.training.TrainingConfig's fields


# The residual's reward: the paper's terms with every unsuccessful step costing beta + gamma, so
# that succeeding sooner pays more than hovering near the hole (docs/residual.md, measured).
RL_REWARD = {"step_offset": -0.5}
# The full run (about 2 h on a 2-core machine: 21 min to the library, 1 h of residual SAC, 195
# rollouts) and the quick one (a few minutes; its residual is barely trained).
FULL = PipelineSize(representation=40, library=20, test=10, epochs=None, rollouts=25,
                    shift_rollouts=10, rl_episodes=None, rl_hours=1.0,
                    rl_training={"eval_episodes": 10, "eval_every": 50, "initial_std": 0.3})
QUICK = PipelineSize(representation=4, library=4, test=2, epochs=1, rollouts=2, shift_rollouts=1,
                     rl_episodes=2, rl_hours=None,
                     rl_training={"episodes_per_iteration": 2, "seed_episodes": 1,
                                  "eval_episodes": 2, "eval_every": 2, "batch_size": 64,
                                  "initial_std": 0.3, "critic_burn_in_updates": 100})
POLICIES = {"openloop": "open-loop replay", "knn": "kNN policy (T+A+pose)",
            "knn_random": "kNN policy, random encoders",
            "residual": "kNN + residual SAC (MimicTouch)"}
# The untrained baseline: randomly initialized encoders of the trained ones' profile, seed 0
# (`Encoders.random`; the workers rebuild them from their identity, random-<profile>-0).
RANDOM_ENCODERS_SEED = 0


@dataclass
class PipelineResult:
    numbers: dict = field(default_factory=dict)
    stage_times_s: dict = field(default_factory=dict)
    skipped: list = field(default_factory=list)


def _demos(scenario, scenario_name, out: Path, size: PipelineSize, seed: int, result,
           processes: int | None, backend: Backend | None) -> dict:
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
                                "test": size.test},
                         processes=processes, backend=backend)
    return {name: dataset_info(f) for name, f in zip(SETS, files)}


def _encoders(out: Path, size: PipelineSize, seed: int) -> str:
    """Trains (or, after an interruption, goes on training: `train_encoders` resumes from its
    checkpoint and trains nothing when every epoch is done) the cpu-profile encoders."""
    from mimictouch_drake.learning.training import train_encoders

    folder = out / "encoders"
    train_encoders(out / "demos" / "representation.h5", folder, profile="cpu", seed=seed,
                   epochs=size.epochs)
    return str(folder)


def _retrieval(out: Path, encoders, random_encoders, result) -> dict:
    """`evaluate_encoders`' report on the test demos (its defaults: 1-NN, 30% of the trajectories
    held out, split seed 0), written to encoder_retrieval.json; read back when it is there and
    made with the random baseline given the trained encoders' audio statistics (a report from
    before that is evaluated again)."""
    from mimictouch_drake.data.dataset import read_dataset
    from mimictouch_drake.eval.encoder_eval import evaluate_encoders

    path = out / "encoder_retrieval.json"
    if path.exists():
        report = ReadJsonObject(path, what="the encoder retrieval stage's report")
        found = (report.get("encoders"), report.get("random_encoders"))
        if found != (encoders.identity, random_encoders.identity):
            raise ValueError(f"{path}: evaluates encoders {found}, not this run's "
                             f"{(encoders.identity, random_encoders.identity)}; remove it to "
                             "evaluate them again")
        if "audio_statistics" in report:
            result.skipped.append("encoder_retrieval")
            return report
    test = out / "demos" / "test.h5"
    report = evaluate_encoders(read_dataset(test, load_raw=False), encoders, random_encoders,
                               where=str(test)).report
    WriteAtomically(path, json.dumps(report, indent=1).encode())
    return report


def _library(out: Path, name: str, encoders, result):
    """The library `name`.npz of the library demos keyed by `encoders` (built, or loaded when
    it is there)."""
    from mimictouch_drake.data.dataset import read_successful
    from mimictouch_drake.policies.knn.library import DemoLibrary

    path = out / f"{name}.npz"
    if path.exists():
        result.skipped.append(name)
        return DemoLibrary.load(path, encoders=encoders), path
    _, good, _ = read_successful(out / "demos" / "library.h5")
    library = DemoLibrary.build(good, encoders, progress=True)
    library.save(path)
    return library, path


def _residual(scenario, scenario_name: str, out: Path, library_path: Path, encoders_dir: str,
              size: PipelineSize, seed: int, processes: int | None,
              backend: Backend | None) -> dict:
    """Trains (or resumes) the residual over the frozen kNN policy; its summary and curve."""
    from mimictouch_drake.rl.training import TrainingConfig, TrainResidual

    result = TrainResidual(scenario, encoders=encoders_dir, library=str(library_path),
                           scenario_name=scenario_name, out=out / "rl",
                           episodes=size.rl_episodes, hours=size.rl_hours,
                           config=TrainingConfig(seed=seed, **size.rl_training),
                           reward=RL_REWARD, processes=processes, backend=backend)
    return {**result.summary(), "iterations": result.iterations, "reward": RL_REWARD,
            "curve": "rl/learning_curve.png"}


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
                scenario_file: Path | str = INSERTION_SCENARIOS,
                backend: Backend | None = None,
                size: PipelineSize | None = None) -> PipelineResult:
    """Runs every stage whose output is missing in `out` (see the module docstring) on `backend`
    (default: worker processes here); the Shift directions are the scenarios of `scenario_file`
    named in `world.SHIFT_SCENARIOS`. `size` replaces QUICK / FULL (e.g. `eval/paper.py`'s own
    quick size); `quick` then only labels the report."""
    import numpy as np

    from mimictouch_drake.data.dataset import read_successful
    from mimictouch_drake.eval.offline import offline_mse
    from mimictouch_drake.eval.rollouts import EvaluateSettings
    from mimictouch_drake.learning.encoders import Encoders
    from mimictouch_drake.policies.factory import LoadEncoders, PolicySpec
    from mimictouch_drake.statistics import FisherExactP

    size = size if size is not None else QUICK if quick else FULL
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    result = PipelineResult()
    clock = time.perf_counter()

    def stage(name):
        nonlocal clock
        now = time.perf_counter()
        result.stage_times_s[name] = now - clock
        clock = now

    demos = _demos(scenario, scenario_name, out, size, seed, result, processes, backend)
    stage("demos")
    encoders_dir = _encoders(out, size, seed)
    stage("encoders")
    encoders = LoadEncoders(encoders_dir)
    random_encoders = Encoders.random(profile=encoders.profile, seed=RANDOM_ENCODERS_SEED)
    retrieval = _retrieval(out, encoders, random_encoders, result)
    stage("encoder_retrieval")
    library, library_path = _library(out, "library", encoders, result)
    stage("library")
    random_library, random_library_path = _library(out, "library_random", random_encoders,
                                                   result)
    stage("library_random")
    mse = offline_mse(library, read_successful(out / "demos" / "test.h5")[1], encoders,
                      seed=seed)["library"]
    stage("offline_mse")
    residual = _residual(scenario, scenario_name, out, library_path, encoders_dir, size, seed,
                         processes, backend)
    stage("residual_sac")
    specs = {"openloop": PolicySpec("openloop", demo=str(out / "demos" / "library.h5")),
             "knn": PolicySpec("knn", library=str(library_path), encoders=encoders_dir),
             "knn_random": PolicySpec("knn", library=str(random_library_path),
                                      encoders=random_encoders.identity),
             "residual": PolicySpec("residual", residual=str(out / "rl"),
                                    library=str(library_path), encoders=encoders_dir)}
    settings = {"": scenario, **{d: LoadScenario(filename=scenario_file,
                                                 scenario_name=SHIFT_SCENARIOS[d])
                                 for d in SHIFT_SCENARIOS}}
    counts = {name: size.rollouts if name == "" else size.shift_rollouts for name in settings}
    evaluations, shifts = {}, {}
    for name, spec in specs.items():
        by_setting = EvaluateSettings(
            settings, spec, n=counts, seed=seed, processes=processes, backend=backend,
            csv_paths={d: out / (f"rollouts_{name}_shift{d}.csv" if d else f"rollouts_{name}.csv")
                       for d in settings})
        evaluations[name] = by_setting.pop("")
        shifts[name] = by_setting
        stage(f"rollouts_{name}")
    picture = _picture(scenario, specs["residual"], seed, out)
    serials = _serials(evaluations["knn"], out)
    magnitudes = [(o.residual_translation_m, o.residual_rotation_rad)
                  for o in evaluations["residual"].outcomes]
    result.numbers = {
        "scenario": scenario_name, "quick": quick, "demos": demos,
        "library": {"keys": len(library), "trajectories": library.num_trajectories,
                    "k": library.k, "encoders": library.encoders_identity},
        "library_random": {"keys": len(random_library), "k": random_library.k,
                           "encoders": random_library.encoders_identity},
        "encoder_retrieval": retrieval, "offline_mse": mse, "residual_sac": residual,
        "rollouts": {name: e.summary() for name, e in evaluations.items()},
        "shifts": {name: {d: e.summary() for d, e in by_direction.items()}
                   for name, by_direction in shifts.items()},
        "residual_vs_knn_p": FisherExactP(evaluations["residual"].successes,
                                          evaluations["residual"].n,
                                          evaluations["knn"].successes, evaluations["knn"].n),
        "knn_vs_random_p": FisherExactP(evaluations["knn"].successes, evaluations["knn"].n,
                                        evaluations["knn_random"].successes,
                                        evaluations["knn_random"].n),
        "residual_magnitude": {"translation_m": float(np.mean([m[0] for m in magnitudes])),
                               "rotation_rad": float(np.mean([m[1] for m in magnitudes]))},
        "picture": picture, "action_serials": serials}
    stage("report")
    WriteAtomically(out / "report.md", PipelineReport(result).encode())
    WriteAtomically(out / "report.json", json.dumps(
        {**result.numbers, "stage_times_s": result.stage_times_s,
         "skipped": result.skipped}, indent=1).encode())
    return result


def SuccessCell(summary: dict) -> str:
    """k/n with the rate and its 95% Wilson interval, as the report's tables print it."""
    return (f"{summary['successes']}/{summary['n']} ({100 * summary['success_rate']:.0f}%, "
            f"{100 * summary['ci_low']:.0f}-{100 * summary['ci_high']:.0f}%)")


def RetrievalCell(details: dict) -> str:
    """Accuracy and, in brackets, balanced accuracy, as the report's retrieval rows print them."""
    return f"{100 * details['accuracy']:.1f}% ({100 * details['balanced_accuracy']:.1f}%)"


def _TrainedVsRandom(n: dict) -> list[str]:
    """The report's lines on trained against random encoders: retrieval and closed loop."""
    r = n["encoder_retrieval"]
    details = r["details"]
    return [
        f"Encoders: trained against random (`{r['random_encoders']}`: the {r['profile']} profile "
        "untrained; in the retrieval with the trained encoders' log-mel statistics, so that the "
        "two differ by their weights alone). Contact-phase retrieval on the test demos: each "
        "held-out sample takes the "
        f"majority phase of its k = {r['k']} nearest training samples ({r['distance']}); "
        f"{len(r['held_out_trajectories'])} of {r['trajectories']} trajectories "
        f"({r['held_out_samples']} samples) held out; always answering the training part's most "
        f"common phase ({r['majority_phase']}) scores {100 * r['majority_accuracy']:.1f}%. "
        "Accuracy, balanced accuracy in brackets:", "",
        "| Encoders: trained vs random | trained | random |", "|---|---|---|",
        f"| touch: contact-phase retrieval | {RetrievalCell(details['tactile'])} | "
        f"{RetrievalCell(details['random_tactile'])} |",
        f"| sound: contact-phase retrieval | {RetrievalCell(details['audio'])} | "
        f"{RetrievalCell(details['random_audio'])} |",
        f"| kNN policy in closed loop on `{n['scenario']}` | {SuccessCell(n['rollouts']['knn'])} "
        f"| {SuccessCell(n['rollouts']['knn_random'])} |", "",
        f"The kNN policy with trained encoders against random ones on `{n['scenario']}`: Fisher's "
        f"exact p = {n['knn_vs_random_p']:.3g} (one-sided). The random encoders' library "
        f"(`library_random.npz`, the same demos): {n['library_random']['keys']} keys, "
        f"k = {n['library_random']['k']}.", ""]


def PipelineReport(result: PipelineResult) -> str:
    n = result.numbers
    d = n["demos"]
    lines = [f"# MimicTouch pipeline on `{n['scenario']}`{' (quick)' if n['quick'] else ''}", "",
             "Simulated human tactile demonstrations, tactile and audio encoders trained on them, "
             "the kNN demonstration library, the residual policy trained online with SAC on top "
             "of it, and the policies in closed loop on the robot (rollouts from randomized start "
             "poses, the same seeds for every policy), and what training the encoders buys: "
             "randomly initialized encoders of the same profile beside the trained ones.", "",
             "| Stage | Result |", "|---|---|"]
    for name in SETS:
        lines.append(f"| {name} demos | {d[name]['trajectories']} trajectories, "
                     f"{d[name]['samples']} samples, outcomes {d[name]['by_outcome']} |")
    lib = n["library"]
    rl = n["residual_sac"]
    lines += [f"| library | {lib['keys']} keys from {lib['trajectories']} trajectories, "
              f"k = {lib['k']}, encoders {lib['encoders'][:12]} |",
              f"| offline MSE (noisy test set) | {n['offline_mse']:.4f} |",
              f"| residual SAC (`rl/`) | {rl['episodes']} training episodes, {rl['env_steps']} "
              f"steps in {rl['wall_time_s'] / 60:.1f} min; on its held-out seeds "
              f"{100 * rl['success_rate']:.0f}% (95% interval {100 * rl['ci_low']:.0f}-"
              f"{100 * rl['ci_high']:.0f}%), the kNN alone {100 * rl['knn_success_rate']:.0f}%; "
              f"the residual below is the actor after {rl['selected_episodes']} episodes, the best "
              f"on those seeds ({100 * rl['selected_success_rate']:.0f}%) |"]
    directions = list(next(iter(n["shifts"].values())))
    lines += ["", f"Successes, rate and 95% Wilson interval; trained on `{n['scenario']}`, the "
              "Shift columns zero-shot (the hole moved 8 mm):", "",
              "| Policy | " + " | ".join([n["scenario"]] + [f"Shift {x}" for x in directions])
              + " |", "|---" * (2 + len(directions)) + "|"]
    for name, label in POLICIES.items():
        cells = [SuccessCell(n["rollouts"][name])] + [SuccessCell(n["shifts"][name][x])
                                                      for x in directions]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    m = n["residual_magnitude"]
    lines += ["", f"kNN + residual against the kNN alone on `{n['scenario']}`: Fisher's exact "
              f"p = {n['residual_vs_knn_p']:.3g} (one-sided). The residual's mean magnitude per "
              f"step: {1000 * m['translation_m']:.2f} mm, {math.degrees(m['rotation_rad']):.2f} "
              "degrees.", "", *_TrainedVsRandom(n),
              "Wall time per stage (s): " + ", ".join(
                  f"{k} {v:.0f}" for k, v in result.stage_times_s.items())
              + (f"; reused from an earlier run: {', '.join(result.skipped)}"
                 if result.skipped else ""),
              "", "Every rollout: `rollouts_<policy>.csv` and "
              "`rollouts_<policy>_shift<direction>.csv`.", "",
              f"![Residual SAC's learning curve]({rl['curve']})", ""]
    serials = n.get("action_serials")
    if serials:
        lines += ["Action serial numbers of the successful kNN rollouts (which step of its "
                  "demonstration each chosen action was; a steady climb means the policy follows "
                  "the demonstrations in order). Trend per rollout (Spearman correlation with the "
                  "step): " + ", ".join("n/a" if c is None else f"{c:.2f}"
                                       for c in serials["trend_correlations"]) + ".",
                  "", f"![Action serial numbers]({serials['plot']})", ""]
    lines += [
        f"![The insertion diagram: station, controller, kNN policy, residual]({n['picture']})",
        ""]
    return "\n".join(lines)
