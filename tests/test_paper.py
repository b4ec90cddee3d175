"""`mimictouch paper`: its report from hand-made numbers, its bad input, and the whole quick run
(every table cell recomputed from the files it ran; a second run rolls out nothing)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from mimictouch_drake.eval.paper import (ABLATION, FULL, QUICK, SOURCES, STAGES,
                                         ExpectedSeconds, PaperReport, RolloutCounts, RunPaper)
from mimictouch_drake.eval.pipeline import POLICIES, SuccessCell
from mimictouch_drake.scenario import LoadScenario
from mimictouch_drake.statistics import FisherExactP, WilsonInterval


def _summary(k, n):
    low, high = WilsonInterval(k, n)
    return {"successes": k, "n": n, "success_rate": k / n, "ci_low": low, "ci_high": high}


def test_the_report_puts_the_papers_numbers_beside_ours_with_intervals_and_p_values():
    numbers = {
        "run": {"size": {"name": "full"}, "seed": 0, "scenario_name": "Default"},
        "stages": {"pipeline": {"wall_time_s": 3600.0, "finished": "t1"},
                   "mulsa": {"wall_time_s": 120.0, "finished": "t2"}},
        "pipeline": {"scenario": "Default", "offline_mse": 0.189,
                     "rollouts": {"openloop": _summary(2, 25), "knn": _summary(8, 25),
                                  "knn_random": _summary(7, 25), "residual": _summary(15, 25)},
                     "shifts": {p: {"+x": _summary(1, 10)} for p in POLICIES},
                     "residual_sac": {}, "figures": ["pipeline/rl/learning_curve.png"],
                     "residual_magnitude": {"translation_m": 0.001, "rotation_rad": 0.01}},
        "mulsa": {"knn_mse": 0.189, "mulsa_mse": 0.219, "mean_action_mse": 0.144,
                  "training": {"epochs": 150, "first_loss": 1.0, "loss": 0.1},
                  "knn_success": _summary(8, 25), "mulsa_success": _summary(2, 25),
                  "figures": []},
        "sources": {"human": {"collection": {"traj_per_hour": 98.4, "usable": 20, "n": 23,
                                             "usable_share": 20 / 23},
                              "success": _summary(9, 25)},
                    "spacemouse": {"collection": {"traj_per_hour": 0.0, "usable": 0, "n": 60,
                                                  "usable_share": 0.0}, "success": None}},
        "ablation": {m: {"mse": 0.1 * (i + 1), "success": _summary(i, 25)}
                     for i, m in enumerate(ABLATION)},
        "generalization": None,
        "sources_rl": {"last": {"human": {"successes": 20, "n": 25, "wall_hours": 1.0,
                                          "episodes": 300, "knn_success_rate": 0.4}},
                       "figure": "sources/learning_curves.png"},
        "figures": [{"file": "knn_distances.png", "caption": "Distances along a rollout"}]}
    text = PaperReport(numbers)
    assert "(full size)" in text and "Quick size" not in text
    assert "| pipeline | 3600 s | t1 |" in text and "| sources | not run | - |" in text
    assert (f"| kNN + residual SAC (MimicTouch) | {SuccessCell(_summary(15, 25))} | "
            f"{SuccessCell(_summary(1, 10))} |") in text
    assert f"Fisher's p = {FisherExactP(15, 25, 8, 25):.3g}" in text
    assert (f"| MULSA | 0.219 | 1.53 | {SuccessCell(_summary(2, 25))} | 4/25 (16%) |") in text
    assert "| kNN (T+A+pose) | 0.189 | 0.21 | 8/25 (32%, " in text
    assert f"kNN against MULSA: Fisher's p = {FisherExactP(8, 25, 2, 25):.3g}" in text
    assert ("| Human (MimicTouch) | 98 | 104 | 20/23 (87%) | 83% | "
            f"{SuccessCell(_summary(9, 25))} | 10/25 (40%) |") in text
    assert "| Hand-guided (kinesthetic) | not run |" in text
    assert "| SpaceMouse (teleoperation) | 0 | 19 | 0/60 (0%) | 38% | no usable demo" in text
    assert "human > spacemouse: -" in text  # no rollouts for spacemouse: no p
    assert (f"| none | 0.100 | 0.62 | {SuccessCell(_summary(0, 25))} | 1/25 (4%) | "
            f"{FisherExactP(3, 25, 0, 25):.3g} |") in text
    assert "| T+A | 0.400 | 0.21 | " in text and text.count("| T+A |") == 1
    assert "## Generalization (Table 2)\n\nnot run" in text
    assert "![pipeline/rl/learning_curve.png](pipeline/rl/learning_curve.png)" in text
    assert (f"| Human (MimicTouch) | {SuccessCell(_summary(20, 25))} | 1.00 h, 300 episodes | "
            "40% | 22/25 (88%) |") in text
    assert "| SpaceMouse (teleoperation) | not run | | | 8/25 (32%) |" in text
    assert "![RL fine-tuning per source](sources/learning_curves.png)" in text
    assert ("### Residual RL per source (the paper's fine-tuning figure)\n\nnot run"
            in PaperReport({**numbers, "sources_rl": None}))
    assert "![Distances along a rollout](figures/knn_distances.png)" in text
    assert "## Figures\n\nnot run" in PaperReport({**numbers, "figures": None})


def test_the_full_size_runs_the_papers_rollout_counts_and_its_estimate_fits_a_night():
    counts = RolloutCounts(FULL)
    assert counts["generalization"] == 4 * (40 + 50 + 50 + 25 * 4)  # the paper's counts, 4 rows
    assert counts["sources"] == 75 and counts["ablation"] == 100 and counts["mulsa"] == 25
    hours = sum(ExpectedSeconds(FULL, workers=2).values()) / 3600
    assert 2 < hours < 8


def test_a_folder_of_another_size_or_bad_arguments_are_errors_naming_them(tmp_path,
                                                                          scenario_file):
    scenario = LoadScenario(filename=scenario_file, scenario_name="Default")
    (tmp_path / "run.json").write_text(json.dumps(
        {"size": {"name": "full"}, "seed": 0, "scenario_name": "Default"}))
    with pytest.raises(ValueError, match=r"size 'full'.*size 'quick'.*another --out"):
        RunPaper(scenario, scenario_name="Default", out=tmp_path, size=QUICK)
    with pytest.raises(ValueError, match="processes: must be >= 1"):
        RunPaper(scenario, scenario_name="Default", out=tmp_path / "x", size=QUICK, processes=0)
    with pytest.raises(ValueError, match="size: expected a PaperSize"):
        RunPaper(scenario, scenario_name="Default", out=tmp_path / "x", size="quick")
    (tmp_path / "file").write_text("")
    with pytest.raises(ValueError, match="exists and is not a folder"):
        RunPaper(scenario, scenario_name="Default", out=tmp_path / "file", size=QUICK)


def _csv_cell(path: Path, seeds) -> tuple[str, dict]:
    """k/n and the interval from a rollout CSV read here with the csv module alone."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["seed"]) for r in rows] == list(seeds), path
    k = sum(r["success"] == "True" for r in rows)
    s = _summary(k, len(rows))
    return SuccessCell(s), s


def CheckReport(out: Path, size=QUICK) -> None:
    """Every table cell of out/report.md, recomputed from the files the run wrote."""
    from mimictouch_drake.data.dataset import read_successful
    from mimictouch_drake.eval.offline import offline_mse
    from mimictouch_drake.policies.factory import LoadEncoders
    from mimictouch_drake.policies.knn.library import DemoLibrary
    from mimictouch_drake.world import SHIFT_SCENARIOS

    report = (out / "report.md").read_text()
    p = size.pipeline
    pipe = out / "pipeline"
    # the pipeline's table: scenario and Shift columns
    cells = {}
    for name, label in POLICIES.items():
        row = [_csv_cell(pipe / f"rollouts_{name}.csv", range(p.rollouts))]
        row += [_csv_cell(pipe / f"rollouts_{name}_shift{d}.csv", range(p.shift_rollouts))
                for d in SHIFT_SCENARIOS]
        cells[name] = row[0][1]
        assert f"| {label} | " + " | ".join(c for c, _ in row) + " |" in report
    r, k = cells["residual"], cells["knn"]
    assert (f"Fisher's p = {FisherExactP(r['successes'], r['n'], k['successes'], k['n']):.3g}"
            in report)
    # the kNN's offline MSE, recomputed from the library and the test set
    encoders = LoadEncoders(str(pipe / "encoders"))
    library = DemoLibrary.load(pipe / "library.npz", encoders=encoders)
    mse = offline_mse(library, read_successful(pipe / "demos" / "test.h5")[1], encoders,
                      seed=0)["library"]
    # MULSA against the kNN: the same seeds as the pipeline's
    mulsa, m = _csv_cell(out / "mulsa" / "rollouts_mulsa.csv", range(p.rollouts))
    knn_cell = _csv_cell(pipe / "rollouts_knn.csv", range(p.rollouts))[0]
    assert f"| kNN (T+A+pose) | {mse:.3f} | 0.21 | {knn_cell} | 10/25 (40%) |" in report
    assert "| MULSA | " in report and f" | 1.53 | {mulsa} | 4/25 (16%) |" in report
    assert (f"kNN against MULSA: Fisher's p = "
            f"{FisherExactP(k['successes'], k['n'], m['successes'], m['n']):.3g}") in report
    # Table 1: usable/attempts from the collected file; success from each source's CSV
    from mimictouch_drake.eval.paper import SOURCE_LABELS, _RlSources

    for source in SOURCES:
        folder = out / "sources" / source
        c = json.loads((folder / "collection.json").read_text())
        line = next(x for x in report.splitlines() if x.startswith(f"| {SOURCE_LABELS[source]} |"))
        assert f"| {c['usable']}/{c['n']} (" in line and c["n"] >= c["usable"]
        if (folder / "library.npz").exists():
            assert _csv_cell(folder / "rollouts_knn.csv", range(size.source_rollouts))[0] in line
    # the ablation: success from its CSVs, the T+A MSE is the pipeline library's own
    for name in ABLATION:
        cell = _csv_cell(out / "ablation" / f"rollouts_{name.replace('+', '')}.csv",
                         range(size.ablation_rollouts))[0]
        line = next(x for x in report.splitlines() if x.startswith(f"| {name} | "))
        assert cell in line
        if name == "T+A":
            assert line.startswith(f"| T+A | {mse:.3f} | 0.21 | ")
    # the generalization table: each row's cells pooled from its CSVs, the same seeds per row
    from mimictouch_drake.eval.generalization import COLUMNS, ROW_LABELS

    manifest = json.loads((out / "generalization" / "manifest.json").read_text())
    for policy, by_key in manifest["csv"].items():
        line = next(x for x in report.splitlines() if x.startswith(f"| {ROW_LABELS[policy]} |"))
        for col in COLUMNS:
            if col.name not in manifest["columns"] or col.not_simulated:
                continue
            rows = []
            for s in col.settings:
                for name in by_key[s.key]:
                    with open(out / "generalization" / name, newline="") as f:
                        rows += list(csv.DictReader(f))
            # every setting's seeds start at the run's seed (blocks for the open-loop demos)
            assert sorted(int(x["seed"]) for x in rows)[0] == manifest["seed"]
            s = _summary(sum(x["success"] == "True" for x in rows), len(rows))
            assert (f"{s['successes']}/{s['n']} ({100 * s['success_rate']:.0f}%, 95% "
                    f"{100 * s['ci_low']:.0f}-{100 * s['ci_high']:.0f}%)") in line
    # the residual per source: the last row of each curve in the table, and the plot
    assert (out / "sources" / "learning_curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for source in SOURCES:
        rl = (pipe if source == "human" else out / "sources" / source) / "rl"
        line = next(x for x in report.splitlines()
                    if x.startswith(f"| {SOURCE_LABELS[source]} |") and " h, " in x
                    or x.startswith(f"| {SOURCE_LABELS[source]} | not run | | |"))
        trained = source == "human" or source in _RlSources(size) and (
            out / "sources" / source / "library.npz").exists()
        assert (rl / "learning_curve.csv").exists() == trained, source
        if trained:
            with open(rl / "learning_curve.csv", newline="") as f:
                last = list(csv.DictReader(f))[-1]
            assert f"| {int(last['successes'])}/{int(last['n'])} (" in line
            assert f"{float(last['wall_hours']):.2f} h, {int(last['episodes'])} episodes" in line
    # the figures: each one listed is a PNG in the report, the action figure from the
    # pipeline's kNN + residual rollouts, the frames of every simulated column's first setting
    figures = json.loads((out / "figures" / "figures.json").read_text())
    files = {f["file"] for f in figures}
    assert {"knn_distances.png", "frames_nominal.png", "action_magnitudes.png"} <= files
    for col in COLUMNS:
        if col.name in manifest["columns"] and not col.not_simulated:
            assert f"frames_{col.settings[0].key}.png" in files
    for f in figures:
        assert (out / "figures" / f["file"]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"![{f['caption']}](figures/{f['file']})" in report
    stages = json.loads((out / "stages.json").read_text())
    assert list(stages) == list(STAGES)
    for name, info in stages.items():
        assert f"| {name} | {info['wall_time_s']:.0f} s | {info['finished']} |" in report


@pytest.mark.slow
def test_the_quick_paper_run_reports_only_what_its_files_say_and_a_second_run_reuses_them(
        quick_pipeline):
    """The paper's pipeline stage is the quick pipeline (the same size, seed and scenario), so
    the run resumes the session's quick pipeline folder (conftest.py) in place: its other four
    stages run here."""
    from mimictouch_drake.cli import main

    out = quick_pipeline.parent
    assert main(["paper", "--quick", "--out", str(out), "--json"]) == 0
    CheckReport(out)
    report = (out / "report.md").read_text()
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*.csv")}
    assert len([p for p in before if p.name != "ablation.csv"]) >= 20
    assert main(["paper", "--quick", "--out", str(out)]) == 0
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*.csv")} == before
    assert (out / "report.md").read_text() == report
