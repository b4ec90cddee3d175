"""Collecting demonstrations into a dataset: nothing duplicated, nothing lost, output checked
first."""

from __future__ import annotations

import pytest
from test_dataset import make_traj

from mimictouch_drake.data.dataset import DatasetError, read_dataset
from mimictouch_drake.demos import collect
from mimictouch_drake.demos.teleop import DemoResult
from mimictouch_drake.scenario import LoadScenario


@pytest.fixture
def scenario(scenario_file):
    return LoadScenario(filename=scenario_file, scenario_name="Default")


@pytest.fixture
def quick_demos(monkeypatch):
    """Demos that take no simulation (the collection's bookkeeping is what is tested here; the
    demos themselves are tested in test_human_demonstrator and test_teleop): the seed's
    trajectory, labelled as a human demo of Default. Records the seeds asked for; raises
    KeyboardInterrupt when the seed in `interrupt_at` comes."""
    asked, interrupt_at = [], set()

    def one(source, scenario, scenario_name, seed, human):
        if seed in interrupt_at:
            raise KeyboardInterrupt
        asked.append(seed)
        traj = make_traj(seed)
        traj.source, traj.scenario = source, scenario_name
        return DemoResult(traj, True, True, 5.0, 0.0)

    monkeypatch.setattr(collect, "_collect_one", one)
    return asked, interrupt_at


def test_a_second_collect_onto_the_same_file_never_duplicates_a_seed(tmp_path, scenario,
                                                                     quick_demos):
    asked, _ = quick_demos
    out = tmp_path / "demos.h5"
    collect.Collect("human", scenario, scenario_name="Default", n=3, seed=0, out=out,
                    progress=False)
    before = out.read_bytes()
    with pytest.raises(ValueError, match=r"seeds 0, 1, 2 .*collect with --seed 3"):
        collect.Collect("human", scenario, scenario_name="Default", n=3, seed=0, out=out,
                        progress=False)
    with pytest.raises(ValueError, match=r"seeds 2 \(1 of those asked for\)"):
        collect.Collect("human", scenario, scenario_name="Default", n=2, seed=2, out=out,
                        progress=False)
    assert out.read_bytes() == before and asked == [0, 1, 2]  # refused before simulating
    collect.Collect("human", scenario, scenario_name="Default", n=2, seed=3, out=out,
                    progress=False)
    # Other sources and scenarios have their own seeds.
    collect.Collect("spacemouse", scenario, scenario_name="Default", n=1, seed=0, out=out,
                    progress=False)
    collect.Collect("human", scenario, scenario_name="Shift", n=1, seed=0, out=out,
                    progress=False)
    seeds = [(t.source, t.scenario, t.seed) for t in read_dataset(out, load_raw=False)]
    assert len(seeds) == len(set(seeds)) == 7


def test_an_output_that_is_not_a_dataset_is_refused_before_any_demo(tmp_path, scenario,
                                                                    quick_demos):
    asked, _ = quick_demos
    out = tmp_path / "notes.h5"
    out.write_text("my notes")
    with pytest.raises(DatasetError, match="notes.h5"):
        collect.Collect("human", scenario, scenario_name="Default", n=2, seed=0, out=out,
                        progress=False)
    assert asked == [] and out.read_text() == "my notes"


def test_an_interrupted_collect_keeps_every_finished_demo_and_no_temporary(tmp_path, scenario,
                                                                           quick_demos):
    asked, interrupt_at = quick_demos
    interrupt_at.add(4)
    out = tmp_path / "demos.h5"
    with pytest.raises(KeyboardInterrupt):
        collect.Collect("human", scenario, scenario_name="Default", n=8, seed=0, out=out,
                        flush_every=10, progress=False)
    assert [t.seed for t in read_dataset(out, load_raw=False)] == [0, 1, 2, 3]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demos.h5"]
