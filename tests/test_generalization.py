"""The generalization table (the paper's Table 2): its columns' scenarios, the scripted insertion
told the true hole pose as the reference row, and the table rendered from the rollouts' CSVs."""

from __future__ import annotations

import re

import numpy as np
import pytest

from mimictouch_drake.eval.generalization import (COLUMNS, PAPER_TABLE, EvaluateGeneralization,
                                                  GeneralizationResults, GeneralizationTable,
                                                  TruePoseScript)
from mimictouch_drake.eval.rollouts import Evaluation, ReadOutcomesCsv, RolloutOutcome
from mimictouch_drake.policies.factory import PolicySpec
from mimictouch_drake.scenario import LoadScenario
from mimictouch_drake.world import FIXTURES, FixturePose

SETTINGS = [s for c in COLUMNS for s in c.settings]
SIMULATED = [c for c in COLUMNS if c.not_simulated is None]
SCRIPTED = PolicySpec("scripted")
# The scripted reference row runs two seeds in every setting of every simulated column.
SEEDS_PER_SETTING = 2


def _load(scenario_file, setting):
    return LoadScenario(filename=scenario_file, scenario_name=setting.scenario_name,
                        scenario_text=setting.scenario_text)


# --- The columns ------------------------------------------------------------------------------


def test_the_columns_are_the_papers_with_its_rollout_counts():
    assert [c.name for c in COLUMNS] == ["Shift", "Tilt 10", "Tilt 20", "Two-stage", "Rigid",
                                         "Soft", "Assem (I)", "Assem"]
    by_name = {c.name: c for c in COLUMNS}
    # Appendix "Generalization Setting": 10 per Shift direction, 25 per tilt direction, 25 else.
    assert [s.n for s in by_name["Shift"].settings] == [10, 10, 10, 10]
    assert [s.n for s in by_name["Tilt 10"].settings] == [25, 25]
    assert [s.n for s in by_name["Tilt 20"].settings] == [25, 25]
    for name in ("Two-stage", "Rigid", "Soft", "Assem (I)"):
        assert by_name[name].n == 25
    # The screwing column has no rollouts, and says why.
    assert by_name["Assem"].settings == ()
    assert by_name["Assem"].not_simulated.startswith("not simulated")
    # Every paper number is k/n with n the paper's rollouts, in every column of both rows.
    for row in PAPER_TABLE.values():
        assert set(row) == set(by_name)
        assert all(0 <= k <= n for k, n in row.values())


@pytest.mark.parametrize("setting", SETTINGS, ids=lambda s: s.key)
def test_every_columns_scenario_loads_and_builds(scenario_file, setting):
    from mimictouch_drake.simulation import MakeInsertionDiagram

    scenario = _load(scenario_file, setting)
    told = TruePoseScript(scenario)
    # The script is told the fixture's pose, tilt included, and nothing else changes.
    np.testing.assert_array_equal(told.script.hole_translation, scenario.fixture.translation)
    np.testing.assert_array_equal(told.script.hole_rpy_deg, scenario.fixture.rpy_deg)
    assert told.fixture == scenario.fixture and told.start == scenario.start
    assert scenario.script.hole_rpy_deg == [0.0, 0.0, 0.0]  # the scenario itself is untouched
    diagram = MakeInsertionDiagram(told)
    assert diagram.HasSubsystemNamed("station") and diagram.HasSubsystemNamed("controller")
    plant = diagram.GetSubsystemByName("station").GetSubsystemByName("plant")
    assert plant.HasBodyNamed("fixture") and plant.HasBodyNamed("peg")


def test_the_columns_vary_what_the_paper_varies(scenario_file):
    by_key = {s.key: _load(scenario_file, s) for s in SETTINGS}
    nominal = FixturePose(LoadScenario(filename=scenario_file, scenario_name="Default").fixture)
    for key, offset in (("shift_px", [0.008, 0, 0]), ("shift_mx", [-0.008, 0, 0]),
                        ("shift_py", [0, 0.008, 0]), ("shift_my", [0, -0.008, 0])):
        np.testing.assert_allclose(FixturePose(by_key[key].fixture).translation()
                                   - nominal.translation(), offset, atol=1e-12)
    for key, degrees in (("tilt10_px", 10), ("tilt10_mx", -10), ("tilt20_px", 20),
                         ("tilt20_mx", -20)):
        z_F = FixturePose(by_key[key].fixture).rotation().matrix()[:, 2]
        # about world y, the hole axis leaning toward +x or -x
        assert np.degrees(np.arctan2(z_F[0], z_F[2])) == pytest.approx(degrees, abs=1e-9)
    assert by_key["two_stage"].fixture.name == "two_stage"
    assert by_key["rigid"].fixture.name == "packing_rigid"
    assert by_key["soft"].fixture.name == "packing_soft"
    assert (by_key["assembly"].fixture.name, by_key["assembly"].peg) == ("threaded_hole",
                                                                        "threaded")


def test_true_pose_script_refuses_an_insert_depth_that_cannot_succeed(scenario_file):
    shallow = LoadScenario(filename=scenario_file, scenario_name="Default",
                           scenario_text="script: {insert_depth: 0.01}")
    with pytest.raises(ValueError, match="insert_depth"):
        TruePoseScript(shallow)


# --- The scripted insertion, told and not told the true pose -----------------------------------


@pytest.fixture(scope="module")
def told(tmp_path_factory, scenario_file):
    """The scripted reference row in every simulated column, two seeds per setting."""
    out = tmp_path_factory.mktemp("generalization")
    n = {c.name: SEEDS_PER_SETTING * len(c.settings) for c in SIMULATED}
    kwargs = dict(out=out, seed=0, n_per_column=n, processes=1, scenario_file=scenario_file)
    return EvaluateGeneralization({"scripted": SCRIPTED}, **kwargs), kwargs


# Columns the true-pose script cannot do: only "Assem" (the screwing after insertion is not
# simulated: COLUMNS says why). Measured: told the true pose, it succeeded from seeds 0 and 1 in
# all 12 settings of the other seven columns (22-28 actions; peg bottoms 30-34 mm deep in the
# 40-50 mm holes, 19.9 mm in the threaded hole, within 1.1 mm of the axis). Believing the Default
# hole instead, it succeeds on the upright-held Tilt 20 +x too (seed 0), but not on any Shift.
@pytest.mark.slow
@pytest.mark.parametrize("setting", [s for c in SIMULATED for s in c.settings],
                         ids=lambda s: s.key)
def test_scripted_told_the_true_pose_succeeds_in_every_setting(told, scenario_file, setting):
    results, _ = told
    evaluation = results.evaluations["scripted"][setting.key]
    assert [o.seed for o in evaluation.outcomes] == list(range(SEEDS_PER_SETTING))
    scenario = _load(scenario_file, setting)
    for o in evaluation.outcomes:
        assert o.success, f"{setting.key} seed {o.seed}: {o.reason}"
        assert o.peg_depth_m >= scenario.fixture.success_depth
        assert o.lateral_offset_m <= FIXTURES[scenario.fixture.name].hole_radius
        assert o.actions <= scenario.controller.max_actions


@pytest.mark.slow
def test_scripted_not_told_fails_in_every_shift_direction(tmp_path, scenario_file):
    """Believing the Default hole, the script misses every shifted hole: the true-pose helper is
    what makes the reference row succeed."""
    results = EvaluateGeneralization({"scripted": SCRIPTED}, out=tmp_path, seed=0,
                                     n_per_column=4, columns=["Shift"], processes=1,
                                     scenario_file=scenario_file, tell_scripted_true_pose=False)
    outcomes = {key: e.outcomes for key, e in results.evaluations["scripted"].items()}
    assert sorted(outcomes) == ["shift_mx", "shift_my", "shift_px", "shift_py"]
    for key, rollouts in outcomes.items():
        assert len(rollouts) == 1
        assert not rollouts[0].success, key
        assert rollouts[0].peg_depth_m < 0.030, key  # never reached the success depth
    assert results.cell("scripted", "Shift")["successes"] == 0


# --- The table, from the CSVs ------------------------------------------------------------------


def _row_cells(table: str, label: str) -> list[str]:
    line = next(x for x in table.splitlines() if x.startswith(f"| {label} |"))
    return [c.strip() for c in line.strip("|").split("|")][1:]


@pytest.mark.slow
def test_the_table_renders_each_cell_from_the_csvs(told):
    results, _ = told
    table = GeneralizationTable(results)
    header = [c.strip() for c in table.splitlines()[0].strip("|").split("|")][1:]
    assert header == [c.name for c in COLUMNS]
    cells = dict(zip(header, _row_cells(table, "Scripted, told the true hole pose (reference)")))
    for column in SIMULATED:
        rows = [o for s in column.settings
                for path in results.csv_paths["scripted"][s.key] for o in ReadOutcomesCsv(path)]
        k, n = sum(o.success for o in rows), len(rows)
        assert n == SEEDS_PER_SETTING * len(column.settings)
        assert cells[column.name].startswith(f"{k}/{n} ("), cells[column.name]
    assert cells["Assem"] == "not simulated"
    assert "Assem: not simulated: the leg model" in table


@pytest.mark.slow
def test_a_second_call_reuses_the_csvs_and_gives_the_same_cells(told):
    results, kwargs = told
    paths = [p for by_key in results.csv_paths.values() for ps in by_key.values() for p in ps]
    stamps = {p: p.stat().st_mtime_ns for p in paths}
    again = EvaluateGeneralization({"scripted": SCRIPTED}, **kwargs)
    assert {p: p.stat().st_mtime_ns for p in paths} == stamps  # no rollout was run again
    for key, evaluation in results.evaluations["scripted"].items():
        first, second = evaluation.outcomes, again.evaluations["scripted"][key].outcomes
        assert second == first
        # the wall times too: they were read back, not measured anew
        assert [o.wall_time_s for o in second] == [o.wall_time_s for o in first]
    assert GeneralizationTable(again) == GeneralizationTable(results)


@pytest.mark.slow
def test_a_pooled_row_splits_the_same_seeds_across_its_specs(tmp_path, scenario_file):
    results = EvaluateGeneralization({"pooled": [SCRIPTED, SCRIPTED]}, out=tmp_path, seed=5,
                                     n_per_column=3, columns=["Rigid"], processes=1,
                                     scenario_file=scenario_file)
    assert [o.seed for o in results.evaluations["pooled"]["rigid"].outcomes] == [5, 6, 7]
    assert [[o.seed for o in ReadOutcomesCsv(p)]
            for p in results.csv_paths["pooled"]["rigid"]] == [[5, 6], [7]]
    assert [p.name for p in results.csv_paths["pooled"]["rigid"]] == ["pooled-0_rigid.csv",
                                                                      "pooled-1_rigid.csv"]


def _outcome(seed: int, success: bool) -> RolloutOutcome:
    return RolloutOutcome(seed=seed, success=success, peg_depth_m=0.03 if success else 0.0,
                          lateral_offset_m=0.0, in_grasp=True, actions=30,
                          reason="success" if success else "missed the hole")


def test_the_table_puts_the_papers_number_beside_ours():
    shift = next(c for c in COLUMNS if c.name == "Shift")
    assem = next(c for c in COLUMNS if c.name == "Assem")
    # MimicTouch: 3 of 4 Shift rollouts (one per direction, the last fails).
    evaluations = {"residual": {s.key: Evaluation([_outcome(0, i < 3)], 1.0)
                                for i, s in enumerate(shift.settings)}}
    table = GeneralizationTable(GeneralizationResults((shift, assem), evaluations))
    shift_cell, assem_cell = _row_cells(table, "kNN + residual (MimicTouch)")
    assert re.match(r"^3/4 \(75%, 95% \d+-\d+%\); paper 37/40 \(92%\)$", shift_cell), shift_cell
    assert assem_cell == "not simulated; paper 13/25 (52%)"
    by_direction = _row_cells(table.split("By setting:")[1], "kNN + residual (MimicTouch)")
    assert by_direction == ["1/1", "1/1", "1/1", "0/1"]


@pytest.mark.parametrize("kwargs, message", [
    (dict(columns=["Shfit"]), "no column 'Shfit'"),
    (dict(columns="Shift"), "list of column names"),
    (dict(n_per_column=0), "positive integer"),
    (dict(n_per_column={"Tilt 30": 2}), "not columns"),
    (dict(seed=-1), "seed"),
])
def test_bad_arguments_are_named(tmp_path, kwargs, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        EvaluateGeneralization({"scripted": SCRIPTED}, out=tmp_path, **{"seed": 0, **kwargs})


@pytest.mark.parametrize("policies, message", [
    ({}, "at least one"),
    ({"a/b": SCRIPTED}, "row key 'a/b'"),
    ({"knn": "knn"}, "policies['knn']: expected a PolicySpec"),
    ({"knn": []}, "policies['knn']: expected a PolicySpec"),
    ({"knn": PolicySpec("knn")}, "needs a library file"),
])
def test_bad_policies_are_named(tmp_path, policies, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        EvaluateGeneralization(policies, out=tmp_path, seed=0, columns=["Rigid"])
