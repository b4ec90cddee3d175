"""The figures of `mimictouch paper` that are not tables (its stage `figures`), each from
rollouts it runs itself, serially, from the pipeline's library, encoders and residual:

- `knn_distances.png`: the paper's per-modality query-to-key distances along one kNN rollout on
  the scenario (`eval/knn_trace.py`, `WriteTracePlot`: each input's distance to the nearest
  neighbour and to the nearest key of that input alone, the neighbours' serials, the peg);
- `action_magnitudes.png`: the paper's appendix comparison of the offline (kNN) and online
  (residual) parts of the final policy's actions: per policy step, the translation (mm) and
  rotation (degrees) of each part, averaged over up to `action_rollouts` successful kNN + residual
  rollouts (`TraceActions`; failures stand in, and the title says so, when fewer succeeded);
- `frames_<setting>.png`: for the scenario and the first setting of every simulated
  generalization column, one kNN rollout's tactile frame and log-mel spectrogram (the audio
  encoder's front end) at the five contact moments of `knn_trace.PhaseMoments`.

`WriteSourceCurves` draws the paper's RL fine-tuning figure (stage `sources_rl`): the residual's
learning curve of each demonstration source on one plot.

`figures.json` lists every figure with its caption; a figure already written is not made again,
so an interrupted stage resumes.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mimictouch_drake.eval.knn_trace import PHASE_MOMENTS, PhaseMoments, WritePng
from mimictouch_drake.files import WriteAtomically

if TYPE_CHECKING:
    from mimictouch_drake.eval.knn_trace import KnnTrace
    from mimictouch_drake.eval.rollouts import RolloutOutcome
    from mimictouch_drake.policies.factory import PolicySpec
    from mimictouch_drake.scenario import Scenario

MANIFEST = "figures.json"


@dataclass
class ActionTrace:
    """One rollout's actions per policy step: the offline policy's a_o and the residual a_r
    (each (T, 6): translation m, rotation rad), as the ActionComposer received them."""

    seed: int
    outcome: RolloutOutcome
    offline: np.ndarray
    residual: np.ndarray


def TraceActions(scenario: Scenario, spec: PolicySpec, seed: int) -> ActionTrace:
    """The rollout of `spec` (the evaluation's own, `RolloutRunner`) from the start drawn with
    `seed`, reading the ActionComposer's two inputs after every policy period."""
    from mimictouch_drake.eval.rollouts import RolloutRunner
    from mimictouch_drake.scenario import RolloutScenario

    runner = RolloutRunner(RolloutScenario(scenario, seed), spec)
    composer = runner.episode.diagram.GetSubsystemByName("controller").GetSubsystemByName(
        "action_composer")
    context = composer.GetMyContextFromRoot(runner.episode.context)
    ports = (composer.GetInputPort("offline_action"), composer.GetInputPort("residual_action"))
    offline, residual = [], []

    def read() -> None:
        offline.append(np.array(ports[0].Eval(context), np.float64))
        residual.append(np.array(ports[1].Eval(context), np.float64))

    outcome = runner.Run(seed, on_step=read)
    return ActionTrace(int(seed), outcome, np.asarray(offline).reshape(-1, 6),
                       np.asarray(residual).reshape(-1, 6))


def _Magnitudes(traces: Sequence[ActionTrace], part: str, rows: slice, scale: float):
    """(steps,) mean and std over the traces of |a[rows]| * scale per step (NaN-padded)."""
    length = max(len(getattr(t, part)) for t in traces)
    values = np.full((len(traces), length), np.nan)
    for i, t in enumerate(traces):
        a = getattr(t, part)
        values[i, :len(a)] = np.linalg.norm(a[:, rows], axis=1) * scale
    return np.nanmean(values, axis=0), np.nanstd(values, axis=0)


def WriteActionMagnitudes(traces: Sequence[ActionTrace], path: str | Path) -> None:
    """A PNG of the offline and residual parts of the actions per step (module docstring)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    if not traces:
        raise ValueError("WriteActionMagnitudes: no rollouts to plot")
    figure = Figure(figsize=(11, 4))
    axes = figure.subplots(1, 2)
    for ax, rows, scale, unit in ((axes[0], slice(0, 3), 1e3, "translation per step (mm)"),
                                  (axes[1], slice(3, 6), 180.0 / np.pi,
                                   "rotation per step (degrees)")):
        for part, label, colour in (("offline", "offline (kNN, IL)", "tab:blue"),
                                    ("residual", "residual (SAC, RL)", "tab:orange")):
            mean, std = _Magnitudes(traces, part, rows, scale)
            steps = np.arange(len(mean))
            ax.plot(steps, mean, color=colour, label=f"{label}: mean {np.nanmean(mean):.3g}")
            ax.fill_between(steps, mean - std, mean + std, color=colour, alpha=0.2)
        ax.set_xlabel("policy step (15 Hz)")
        ax.set_ylabel(unit)
        ax.legend(fontsize=8)
    successes = sum(t.outcome.success for t in traces)
    figure.suptitle(f"kNN + residual: the two parts of the action, mean +/- std over "
                    f"{len(traces)} rollout(s) (seeds {[t.seed for t in traces]}; "
                    f"{successes} successful)", fontsize=10)
    WritePng(figure, path)


def WriteSettingFrames(trace: KnnTrace, label: str, path: str | Path) -> None:
    """A PNG of one traced rollout (kept images and audio): the tactile frame and the log-mel
    spectrogram of the audio window at each of the five contact moments of its own phases."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    from mimictouch_drake.learning.byol_a import BYOLAConfig, log_mel_spectrogram

    if trace.images is None or trace.audio is None:
        raise ValueError("WriteSettingFrames: the trace kept no tactile frames or audio "
                         "(TraceKnnRollout(..., keep_images=True, keep_audio=True))")
    moments = PhaseMoments(trace.column("phase"))
    config = BYOLAConfig()
    figure = Figure(figsize=(3.0 * len(PHASE_MOMENTS), 5.2))
    axes = figure.subplots(2, len(PHASE_MOMENTS), squeeze=False)
    for c, moment in enumerate(PHASE_MOMENTS):
        i = moments[moment]
        top, bottom = axes[0, c], axes[1, c]
        top.set_title(moment, fontsize=10)
        for ax in (top, bottom):
            ax.set_xticks([])
            ax.set_yticks([])
        if i is None:
            top.text(0.5, 0.5, "never reached", ha="center", va="center", transform=top.transAxes)
            continue
        top.imshow(trace.images[i])
        top.set_xlabel(f"tick {i}", fontsize=8)
        mel = log_mel_spectrogram(trace.audio[i:i + 1].astype(np.float32), config)[0]
        bottom.imshow(mel, origin="lower", aspect="auto", cmap="magma")
        bottom.set_xlabel(f"log-mel, {config.n_mels} bins {config.f_min:.0f}-"
                          f"{config.f_max:.0f} Hz", fontsize=7)
    axes[0, 0].set_ylabel("tactile", fontsize=9)
    axes[1, 0].set_ylabel("audio window", fontsize=9)
    o = trace.outcome
    figure.suptitle(f"{label}: kNN rollout, seed {trace.seed}, {o.reason}", fontsize=10)
    WritePng(figure, path)


def WritePaperFigures(scenario: Scenario, *, scenario_name: str, out: Path | str, library: str,
                      encoders: str, demos: Path | str, residual: Path | str,
                      residual_outcomes: Sequence[RolloutOutcome],
                      settings: Sequence[tuple[str, str, Scenario]], seed: int,
                      action_rollouts: int = 3) -> list[dict]:
    """Writes the figures of the module docstring into `out` that are not there yet and
    `figures.json`; returns its entries ({"file", "caption"}). `residual_outcomes`: the
    pipeline's kNN + residual rollouts on `scenario` (their successful seeds are traced first);
    `settings`: (key, label, scenario) of the generalization settings to show."""
    from mimictouch_drake.eval.knn_trace import TraceKnnRollout, WriteTracePlot
    from mimictouch_drake.policies.factory import PolicySpec

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    entries = []
    name = f"`{scenario_name}`"

    def want(file: str, caption: str) -> bool:
        entries.append({"file": file, "caption": caption})
        return not (out / file).exists()

    nominal = None
    if want("knn_distances.png", f"Per-modality query-to-key distances along the kNN rollout "
                                 f"from seed {seed} on {name}"):
        nominal = TraceKnnRollout(scenario, library, encoders, seed, demos_path=demos,
                                  keep_audio=True)
        WriteTracePlot(nominal, out / "knn_distances.png")
    if want("frames_nominal.png", f"Tactile frames and spectrograms on {name} (kNN, seed {seed})"):
        if nominal is None:
            nominal = TraceKnnRollout(scenario, library, encoders, seed, keep_audio=True)
        WriteSettingFrames(nominal, scenario_name, out / "frames_nominal.png")
    for key, label, setting in settings:
        if want(f"frames_{key}.png", f"Tactile frames and spectrograms, {label} (kNN, seed "
                                     f"{seed})"):
            trace = TraceKnnRollout(setting, library, encoders, seed, keep_audio=True)
            WriteSettingFrames(trace, label, out / f"frames_{key}.png")
    if want("action_magnitudes.png", "The offline (kNN) and residual parts of the final "
                                     "policy's actions per step"):
        ordered = sorted(residual_outcomes, key=lambda o: (not o.success, o.seed))
        seeds = [o.seed for o in ordered[:action_rollouts]]
        if not seeds:
            raise ValueError("WritePaperFigures: no kNN + residual rollouts to trace")
        spec = PolicySpec("residual", residual=str(residual), library=library, encoders=encoders)
        WriteActionMagnitudes([TraceActions(scenario, spec, s) for s in seeds],
                              out / "action_magnitudes.png")
    WriteAtomically(out / MANIFEST, json.dumps(entries, indent=1).encode())
    return entries


def ReadCurve(path: Path) -> list[dict]:
    """The rows of a residual's learning_curve.csv as numbers."""
    with open(path, newline="") as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def WriteSourceCurves(curves: Mapping[str, Path], path: Path) -> None:
    """The paper's figure of RL fine-tuning per demonstration source: each source's success on
    its held-out seeds (95% Wilson) against wall-clock hours, its kNN alone dashed."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    figure = Figure(figsize=(7, 4.5))
    ax = figure.subplots()
    for (label, csv_path), colour in zip(curves.items(), ("tab:red", "tab:blue", "tab:green")):
        rows = ReadCurve(csv_path)
        x = [r["wall_hours"] for r in rows]
        ax.plot(x, [r["success_rate"] for r in rows], marker="o", color=colour, label=label)
        ax.fill_between(x, [r["ci_low"] for r in rows], [r["ci_high"] for r in rows],
                        color=colour, alpha=0.15)
        if rows:
            ax.axhline(rows[0]["knn_success_rate"], color=colour, ls="--", lw=0.8)
    ax.set_xlabel("wall-clock hours of residual SAC")
    ax.set_ylabel("success on held-out seeds (95% Wilson)")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, title="kNN + residual from (dashed: kNN alone)", title_fontsize=8)
    WritePng(figure, path)
