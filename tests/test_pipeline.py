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
