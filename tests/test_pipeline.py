"""The pipeline's resumption rule and its report (the whole run is `mimictouch pipeline --quick`)."""

from __future__ import annotations

import json

import pytest

from mimictouch_drake.eval.pipeline import (PipelineReport, PipelineResult, RunPipeline,
                                            _retrieval)
from mimictouch_drake.scenario import LoadScenario


def test_a_partly_collected_demo_folder_is_an_error_naming_the_files(tmp_path, scenario_file):
    (tmp_path / "demos").mkdir()
    (tmp_path / "demos" / "representation.h5").write_bytes(b"")
    scenario = LoadScenario(filename=scenario_file, scenario_name="Default")
    with pytest.raises(ValueError, match=r"representation.h5.*library.h5.*test.h5"):
        RunPipeline(scenario, scenario_name="Default", out=tmp_path, quick=True)


def test_a_stored_retrieval_report_is_reused_only_for_the_same_encoders(tmp_path):
    """The stage reads its file back without evaluating (there are no demos here to evaluate),
    and refuses a file written for other encoders, naming it."""
    from types import SimpleNamespace

    stored = {"encoders": "ab" * 32, "random_encoders": "random-cpu-0", "tactile_accuracy": 0.5,
              "audio_statistics": [-6.0, 2.5]}
    (tmp_path / "encoder_retrieval.json").write_text(json.dumps(stored))
    trained, random = SimpleNamespace(identity="ab" * 32), SimpleNamespace(identity="random-cpu-0")
    result = PipelineResult()
    assert _retrieval(tmp_path, trained, random, result) == stored
    assert result.skipped == ["encoder_retrieval"]
    with pytest.raises(ValueError, match=r"encoder_retrieval.json.*'cd.*remove it"):
        _retrieval(tmp_path, SimpleNamespace(identity="cd" * 32), random, PipelineResult())
    # A report from before the random baseline got the trained statistics is evaluated again
    # (here it looks for the test demos, which this folder lacks).
    del stored["audio_statistics"]
    (tmp_path / "encoder_retrieval.json").write_text(json.dumps(stored))
    with pytest.raises(Exception, match=r"test.h5"):
        _retrieval(tmp_path, trained, random, PipelineResult())


def test_the_report_states_every_stage_side_by_side_and_links_the_pictures():
    info = {"trajectories": 3, "samples": 180, "by_outcome": {"success": 3}}

    def summary(k, n=4):
        return {"successes": k, "n": n, "success_rate": k / n, "ci_low": 0.15, "ci_high": 0.85,
                "wall_time_s": 30.0}

    def scores(accuracy, balanced):
        return {"accuracy": accuracy, "balanced_accuracy": balanced}

    retrieval = {"encoders": "ab" * 32, "random_encoders": "random-cpu-0", "profile": "cpu",
                 "k": 1, "distance": "L2", "trajectories": 2, "held_out_trajectories": [1],
                 "held_out_samples": 57, "majority_phase": "sliding", "majority_accuracy": 0.4,
                 "details": {"tactile": scores(0.912, 0.8), "random_tactile": scores(0.5, 0.25),
                             "audio": scores(0.75, 0.6), "random_audio": scores(0.625, 0.3125)}}
    result = PipelineResult(
        numbers={"scenario": "Default", "quick": True, "encoder_retrieval": retrieval,
                 "library_random": {"keys": 170, "k": 8, "encoders": "random-cpu-0"},
                 "demos": {"representation": info, "library": info, "test": info},
                 "library": {"keys": 180, "trajectories": 3, "k": 5, "encoders": "ab" * 32},
                 "offline_mse": 0.0421, "picture": "diagram.svg",
                 "residual_sac": {"episodes": 40, "env_steps": 3100, "wall_time_s": 600.0,
                                  "success_rate": 0.7, "ci_low": 0.4, "ci_high": 0.89,
                                  "knn_success_rate": 0.3, "selected_episodes": 30,
                                  "selected_success_rate": 0.8, "curve": "rl/learning_curve.png"},
                 "rollouts": {"openloop": summary(0), "knn": summary(2), "knn_random": summary(1),
                              "residual": summary(3)},
                 "shifts": {"openloop": {"+x": summary(0, 1), "-y": summary(1, 1)},
                            "knn": {"+x": summary(1, 1), "-y": summary(0, 1)},
                            "knn_random": {"+x": summary(0, 1), "-y": summary(0, 1)},
                            "residual": {"+x": summary(1, 1), "-y": summary(1, 1)}},
                 "residual_vs_knn_p": 0.5, "knn_vs_random_p": 0.25,
                 "residual_magnitude": {"translation_m": 0.00123, "rotation_rad": 0.0349}},
        stage_times_s={"demos": 61.0, "encoders": 120.0}, skipped=["demos"])
    text = PipelineReport(result)
    assert "(quick)" in text and "0.0421" in text and "k = 5" in text
    assert ("| residual SAC (`rl/`) | 40 training episodes, 3100 steps in 10.0 min; on its "
            "held-out seeds 70% (95% interval 40-89%), the kNN alone 30%; the residual below "
            "is the actor after 30 episodes, the best on those seeds (80%) |") in text
    assert "| Policy | Default | Shift +x | Shift -y |" in text
    assert "| kNN policy (T+A+pose) | 2/4 (50%, 15-85%) | 1/1 (100%, 15-85%) | 0/1 (0%" in text
    assert "| open-loop replay | 0/4 (0%, 15-85%) |" in text
    assert "| kNN + residual SAC (MimicTouch) | 3/4 (75%" in text
    assert "| kNN policy, random encoders | 1/4 (25%, 15-85%) | 0/1 (0%, 15-85%) | 0/1 (0%" in text
    assert "| Encoders: trained vs random | trained | random |" in text
    assert "| touch: contact-phase retrieval | 91.2% (80.0%) | 50.0% (25.0%) |" in text
    assert "| sound: contact-phase retrieval | 75.0% (60.0%) | 62.5% (31.2%) |" in text
    assert "| kNN policy in closed loop on `Default` | 2/4 (50%, 15-85%) | 1/4 (25%" in text
    assert "against random ones on `Default`: Fisher's exact p = 0.25 (one-sided)" in text
    assert "`random-cpu-0`" in text and "1 of 2 trajectories (57 samples) held out" in text
    assert "(sliding) scores 40.0%" in text and "170 keys, k = 8" in text
    assert "Fisher's exact p = 0.5 (one-sided)" in text and "1.23 mm, 2.00 degrees" in text
    assert "demos 61, encoders 120" in text and "reused from an earlier run: demos" in text
    assert "](diagram.svg)" in text and "](rl/learning_curve.png)" in text


@pytest.mark.slow
def test_the_quick_pipeline_runs_and_every_number_in_its_report_comes_from_the_files(
        quick_pipeline):
    """`mimictouch pipeline --quick`, as the README's first command runs it; then each figure of
    report.md is recomputed from the files beside it (datasets, library, encoders, rollout CSVs):
    a report that said something its files do not would fail here."""
    import csv

    from mimictouch_drake.cli import main
    from mimictouch_drake.data.dataset import dataset_info, read_dataset, read_successful
    from mimictouch_drake.eval.encoder_eval import evaluate_encoders
    from mimictouch_drake.eval.offline import offline_mse
    from mimictouch_drake.eval.rollouts import ReadOutcomesCsv, WilsonInterval
    from mimictouch_drake.policies.factory import LoadEncoders
    from mimictouch_drake.policies.knn.library import DemoLibrary

    out = quick_pipeline  # conftest.py: main(["pipeline", "--quick", "--out", ..., "--json"])
    report = (out / "report.md").read_text()
    numbers = json.loads((out / "report.json").read_text())

    for name in ("representation", "library", "test"):
        info = dataset_info(out / "demos" / f"{name}.h5")
        assert numbers["demos"][name]["trajectories"] == info["trajectories"]
        assert (f"| {name} demos | {info['trajectories']} trajectories, {info['samples']} "
                f"samples, outcomes {info['by_outcome']} |") in report
    encoders = LoadEncoders(str(out / "encoders"))
    library = DemoLibrary.load(out / "library.npz", encoders=encoders)
    assert (f"| library | {len(library)} keys from {library.num_trajectories} trajectories, "
            f"k = {library.k}, encoders {library.encoders_identity[:12]} |") in report
    mse = offline_mse(library, read_successful(out / "demos" / "test.h5")[1], encoders,
                      seed=0)["library"]
    assert f"| offline MSE (noisy test set) | {mse:.4f} |" in report
    from mimictouch_drake.eval.pipeline import POLICIES, QUICK, RetrievalCell, SuccessCell
    from mimictouch_drake.statistics import FisherExactP
    from mimictouch_drake.world import SHIFT_SCENARIOS

    def cell(path, seeds):
        outcomes = ReadOutcomesCsv(path)
        assert [o.seed for o in outcomes] == list(seeds)
        k, n = sum(o.success for o in outcomes), len(outcomes)
        low, high = WilsonInterval(k, n)
        return SuccessCell({"successes": k, "n": n, "success_rate": k / n, "ci_low": low,
                            "ci_high": high}), outcomes

    default = {}
    for name, label in POLICIES.items():
        cells = []
        cells.append(cell(out / f"rollouts_{name}.csv", range(QUICK.rollouts))[0])
        default[name] = ReadOutcomesCsv(out / f"rollouts_{name}.csv")
        for d in SHIFT_SCENARIOS:
            cells.append(cell(out / f"rollouts_{name}_shift{d}.csv", range(1))[0])
        assert f"| {label} | " + " | ".join(cells) + " |" in report
    k = {name: sum(o.success for o in outcomes) for name, outcomes in default.items()}
    n = QUICK.rollouts
    assert f"Fisher's exact p = {FisherExactP(k['residual'], n, k['knn'], n):.3g}" in report
    trained, random = (cell(out / f"rollouts_{name}.csv", range(n))[0]
                       for name in ("knn", "knn_random"))
    assert f"| kNN policy in closed loop on `Default` | {trained} | {random} |" in report
    assert (f"against random ones on `Default`: Fisher's exact p = "
            f"{FisherExactP(k['knn'], n, k['knn_random'], n):.3g} (one-sided)") in report
    # trained against random encoders: the random-encoder library and the retrieval, redone
    random_encoders = LoadEncoders("random-cpu-0")
    random_library = DemoLibrary.load(out / "library_random.npz", encoders=random_encoders)
    assert random_library.num_trajectories == library.num_trajectories
    assert f"{len(random_library)} keys, k = {random_library.k}." in report
    retrieval = evaluate_encoders(read_dataset(out / "demos" / "test.h5", load_raw=False),
                                  encoders, random_encoders).report
    assert json.loads((out / "encoder_retrieval.json").read_text()) == retrieval == \
        numbers["encoder_retrieval"]
    for modality, feature in (("touch", "tactile"), ("sound", "audio")):
        d = retrieval["details"]
        assert (f"| {modality}: contact-phase retrieval | {RetrievalCell(d[feature])} | "
                f"{RetrievalCell(d['random_' + feature])} |") in report
    assert (f"{len(retrieval['held_out_trajectories'])} of "
            f"{numbers['demos']['test']['trajectories']} trajectories "
            f"({retrieval['held_out_samples']} samples) held out") in report
    assert (f"most common phase ({retrieval['majority_phase']}) scores "
            f"{100 * retrieval['majority_accuracy']:.1f}%") in report
    # the residual's own magnitudes are in its CSV, and the kNN's rollouts have none
    assert all(o.residual_translation_m == 0.0 for o in default["knn"])
    # the residual stage: its checkpoint and curve, and the report's line from them
    with open(out / "rl" / "learning_curve.csv") as f:
        rows = list(csv.DictReader(f))
    last = rows[-1]
    assert int(last["episodes"]) == numbers["residual_sac"]["episodes"] == 2
    assert (f"| residual SAC (`rl/`) | 2 training episodes, {last['env_steps']} steps") in report
    assert (out / "rl" / "learning_curve.png").exists() and (out / "rl" / "residual.pt").exists()
    assert (out / numbers["picture"]).exists() and f"]({numbers['picture']})" in report
    if numbers["action_serials"]:
        assert (out / numbers["action_serials"]["plot"]).exists()

    # a second run resumes: every stage's output is there, so nothing is trained or rolled out
    # again and the tables are the same
    before = {p.name: p.stat().st_mtime_ns for p in out.glob("rollouts_*.csv")}
    checkpoint = (out / "rl" / "checkpoint.pt").stat().st_mtime_ns
    assert main(["pipeline", "--quick", "--out", str(out)]) == 0
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("rollouts_*.csv")} == before
    assert (out / "rl" / "checkpoint.pt").stat().st_mtime_ns == checkpoint
    again = (out / "report.md").read_text()
    assert [line for line in again.splitlines() if line.startswith("|")] == [
        line for line in report.splitlines() if line.startswith("|")]
    assert "reused from an earlier run: demos, encoder_retrieval, library, library_random" in again
