"""Teleoperation baselines: a SpaceMouse operator (sight only) and hand guiding (sight and touch)."""

import json

import numpy as np
import pytest

from mimictouch_drake.cli import main
from mimictouch_drake.data.dataset import read_dataset
from mimictouch_drake.demos.collect import RESET_TIME_S
from mimictouch_drake.scenario import LoadScenario


@pytest.fixture(scope="module")
def table_1(tmp_path_factory, scenario_file):
    """{source: (its `Collect` report, its trajectories)}: 4 demos from each of the three sources
    on Default, seeds 0-3 (the human's of the paper's quality mix), as `collect` writes them."""
    from mimictouch_drake.demos.collect import PAPER_MIX, Collect
    from mimictouch_drake.demos.human.config import HumanDemoConfig

    scenario = LoadScenario(filename=scenario_file, scenario_name="Default")
    folder = tmp_path_factory.mktemp("table_1")
    sets = {}
    for source in ("human", "handguided", "spacemouse"):
        report = Collect(source, scenario, scenario_name="Default", n=4, seed=0,
                         out=folder / f"{source}.h5", human=HumanDemoConfig(**PAPER_MIX),
                         progress=False).asdict()
        sets[source] = report, read_dataset(folder / f"{source}.h5", load_raw=False)
    return sets


@pytest.mark.slow
def test_hand_guiding_is_faster_than_the_spacemouse_and_both_record_at_5_hz(table_1):
    first_two = {source: [t for t in table_1[source][1] if t.seed in (0, 1)]
                 for source in ("handguided", "spacemouse")}
    mouse, hand = first_two["spacemouse"], first_two["handguided"]
    assert len(mouse) == len(hand) == 2
    assert max(t.time[-1] for t in hand) < min(t.time[-1] for t in mouse)
    for t in mouse + hand:
        assert np.allclose(np.diff(t.time), 0.2)
        assert t.rate_hz == 5.0
        # Usable: a success within 100 actions at 5 Hz; a longer success is "suboptimal".
        actions = len(t) - 1
        assert t.outcome in ("success", "suboptimal", "failure")
        assert actions <= 100 if t.outcome == "success" else True
        assert actions > 100 if t.outcome == "suboptimal" else True
        # Actions reproduce the recorded poses (the convention of actions.py).
        assert np.allclose(t.action[-1], 0.0)


def test_hand_guiding_feels_the_rim_and_the_spacemouse_does_not(scenario_file):
    """Both operators believe the hole 4.5 mm off where it is (2.5 mm is the clearance), so
    the peg lands on the rim: the hand-guided operator feels it and searches; the mouse pushes."""
    from mimictouch_drake.demos.teleop_operator import HAND_GUIDED, SPACEMOUSE, TeleopOperator
    from mimictouch_drake.panda import PegBottomOffset
    from mimictouch_drake.simulation import InsertionEpisode

    phases = {}
    for name, preset in (("hand", HAND_GUIDED), ("mouse", SPACEMOUSE)):
        scenario = LoadScenario(filename=scenario_file, scenario_name="Default",
                                scenario_text="{controller: {max_actions: 150}}")
        hole = np.asarray(scenario.fixture.translation) + [0.0045, 0.0, 0.0]  # it believes wrong
        operator = TeleopOperator(preset=preset, rate=15.0, hole_translation=hole,
                                  peg_bottom_offset=PegBottomOffset(scenario.peg), seed=1,
                                  sight_noise=0.0)
        assert operator.HasInputPort("contact_force") == (preset.touch is not None)
        episode = InsertionEpisode(scenario, policy=operator)
        episode.run(duration=8.0)
        phases[name] = episode.outcome()
        jams = operator.jams(operator.GetMyContextFromRoot(episode.context))
        assert jams >= 1 if name == "hand" else jams == 0  # only the hand felt the rim
    assert phases["hand"].peg_depth_m > phases["mouse"].peg_depth_m + 0.01


def test_collect_command_writes_a_dataset_and_reports(tmp_path, capsys):
    out = tmp_path / "hg.h5"
    assert main(["collect", "--source", "handguided", "--n", "2", "--out", str(out),
                 "--reset_time", "5", "--json"]) == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert {"n", "successes", "usable", "sim_hours", "traj_per_hour", "usable_share",
            "wall_time_s"} <= set(report)
    assert report["n"] == 2
    trajectories = read_dataset(out, load_raw=False)
    assert len(trajectories) == 2 and all(t.source == "handguided" for t in trajectories)
    hours = report["sim_hours"]
    assert report["traj_per_hour"] == pytest.approx(report["usable"] / hours)
    # The override replaces the source's modelled reset; each attempt is its demo plus the reset.
    assert report["reset_time_s"] == 5.0 != RESET_TIME_S["handguided"]
    assert hours * 3600 == pytest.approx(report["demo_time_s"] + 2 * 5.0)
    assert 0 < report["demo_time_s"] <= 2 * 30.0


@pytest.mark.slow
def test_throughput_ranks_as_in_the_papers_table_1(table_1):
    """Human > hand-guided > SpaceMouse, in usable trajectories per hour and in usable share
    (the paper: 104 > 44 > 19 per hour, 83% > 59% > 38%), on the same seeds."""
    reports = {source: report for source, (report, _) in table_1.items()}
    for source, report in reports.items():  # each source with its own reset, from Table 1
        assert report["reset_time_s"] == RESET_TIME_S[source]
        assert report["sim_hours"] * 3600 == pytest.approx(
            report["demo_time_s"] + report["n"] * RESET_TIME_S[source])
        assert report["usable"] == sum(t.outcome == "success" for t in table_1[source][1])
    assert RESET_TIME_S["human"] < RESET_TIME_S["handguided"] < RESET_TIME_S["spacemouse"]
    rate = [reports[s]["traj_per_hour"] for s in ("human", "handguided", "spacemouse")]
    share = [reports[s]["usable_share"] for s in ("human", "handguided", "spacemouse")]
    assert rate[0] > rate[1] > rate[2], reports
    assert share[0] >= share[1] >= share[2] and share[0] > share[2], reports
