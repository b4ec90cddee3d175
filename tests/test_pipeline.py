"""The pipeline's resumption rule and its report (the whole run is `mimictouch pipeline --quick`)."""

from __future__ import annotations

import pytest

from mimictouch_drake.eval.pipeline import PipelineReport, PipelineResult, RunPipeline
from mimictouch_drake.scenario import LoadScenario


def test_a_partly_collected_demo_folder_is_an_error_naming_the_files(tmp_path, scenario_file):
    (tmp_path / "demos").mkdir()
    (tmp_path / "demos" / "representation.h5").write_bytes(b"")
    scenario = LoadScenario(filename=scenario_file, scenario_name="Default")
    with pytest.raises(ValueError, match=r"representation.h5.*library.h5.*test.h5"):
        RunPipeline(scenario, scenario_name="Default", out=tmp_path, quick=True)


def test_the_report_states_every_stage_and_links_the_picture():
    info = {"trajectories": 3, "samples": 180, "by_outcome": {"success": 3}}
    summary = {"successes": 2, "n": 4, "success_rate": 0.5, "ci_low": 0.15, "ci_high": 0.85,
               "wall_time_s": 30.0}
    result = PipelineResult(
        numbers={"scenario": "Default", "quick": True,
                 "demos": {"representation": info, "library": info, "test": info},
                 "library": {"keys": 180, "trajectories": 3, "k": 5, "encoders": "ab" * 32},
                 "offline_mse": 0.0421, "picture": "diagram.svg",
                 "rollouts": {"knn": summary, "openloop": {**summary, "successes": 0}}},
        stage_times_s={"demos": 61.0, "encoders": 120.0}, skipped=["demos"])
    text = PipelineReport(result)
    assert "(quick)" in text and "0.0421" in text and "k = 5" in text
    assert "| kNN policy (T+A+pose) | 2/4 successes (50%, 95% interval 15-85%) |" in text
    assert "| open-loop replay | 0/4 successes" in text
    assert "demos 61, encoders 120" in text and "reused from an earlier run: demos" in text
    assert "](diagram.svg)" in text


@pytest.mark.slow
def test_the_quick_pipeline_runs_and_every_number_in_its_report_comes_from_the_files(tmp_path):
    """`mimictouch pipeline --quick`, as the README's first command runs it; then each figure of
    report.md is recomputed from the files beside it (datasets, library, encoders, rollout CSVs):
    a report that said something its files do not would fail here."""
    import json

    from mimictouch_drake.cli import main
    from mimictouch_drake.data.dataset import dataset_info, read_successful
    from mimictouch_drake.eval.offline import offline_mse
    from mimictouch_drake.eval.rollouts import ReadOutcomesCsv, WilsonInterval
    from mimictouch_drake.policies.factory import LoadEncoders
    from mimictouch_drake.policies.knn.library import DemoLibrary

    out = tmp_path / "run"
    assert main(["pipeline", "--quick", "--out", str(out), "--json"]) == 0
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
    for name, label in (("knn", "kNN policy (T+A+pose)"), ("openloop", "open-loop replay")):
        outcomes = ReadOutcomesCsv(out / f"rollouts_{name}.csv")
        k, n = sum(o.success for o in outcomes), len(outcomes)
        low, high = WilsonInterval(k, n)
        assert n == 4 and [o.seed for o in outcomes] == [0, 1, 2, 3]
        assert (f"| {label} | {k}/{n} successes ({100 * k / n:.0f}%, 95% interval "
                f"{100 * low:.0f}-{100 * high:.0f}%) |") in report
    assert (out / numbers["picture"]).exists() and f"]({numbers['picture']})" in report
    if numbers["action_serials"]:
        assert (out / numbers["action_serials"]["plot"]).exists()
