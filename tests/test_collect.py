"""Collecting demonstrations into a dataset: nothing duplicated, nothing lost, output checked
first; in worker processes, the demos, the flushes and the counts of a serial run."""

from __future__ import annotations

import pytest
from test_dataset import make_traj

from mimictouch_drake.backends.backend import Backend, WorkerPool
from mimictouch_drake.data import dataset
from mimictouch_drake.data.dataset import DatasetError, read_dataset
from mimictouch_drake.data.schema import ARRAY_FIELDS
from mimictouch_drake.demos import collect
from mimictouch_drake.demos.human.config import HumanDemoConfig
from mimictouch_drake.demos.human.station import DemoKind
from mimictouch_drake.demos.teleop import DemoResult
from mimictouch_drake.scenario import LoadScenario


@pytest.fixture
def scenario(scenario_file):
    return LoadScenario(filename=scenario_file, scenario_name="Default")


@pytest.fixture
def quick_demos(monkeypatch):
    """Demos that take no simulation (the collection's bookkeeping is what is tested here; the
    demos themselves are tested in test_human_demonstrator and test_teleop): the seed's
    trajectory, labelled as a human demo of Default, taking 5 + seed / 10 simulated seconds.
    Records the seeds asked for; raises KeyboardInterrupt when the seed in `interrupt_at` comes,
    ValueError for a seed in `error_at`; a seed in `fail_at` gives a failed demo. They run in
    this process only (processes=1, or the reordering backend below)."""
    asked, interrupt_at, error_at, fail_at = [], set(), set(), set()

    def one(source, scenario, scenario_name, seed, human):
        if seed in interrupt_at:
            raise KeyboardInterrupt
        if seed in error_at:
            raise ValueError(f"demo seed {seed} went wrong")
        asked.append(seed)
        good = seed not in fail_at
        traj = make_traj(seed, outcome="success" if good else "failure")
        traj.source, traj.scenario = source, scenario_name
        return DemoResult(traj, good, good, 5.0 + seed / 10, 0.0)

    monkeypatch.setattr(collect, "_collect_one", one)
    return asked, interrupt_at, error_at, fail_at


@pytest.fixture
def appends(monkeypatch):
    """The seeds of each append to a dataset, in the order they came."""
    batches = []

    def append(path, trajectories):
        batches.append([t.seed for t in trajectories])
        return dataset.append_trajectories(path, trajectories)

    monkeypatch.setattr(collect, "append_trajectories", append)
    return batches


CTRL_C = "ctrl-c"


class _ReorderedPool(WorkerPool):
    def __init__(self, order, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.order = order

    def results(self, run, jobs):
        state, jobs = self.setup(self.payload, self.files), list(jobs)
        for i in self.order:
            if i == CTRL_C:
                raise KeyboardInterrupt
            if i < len(jobs):
                yield i, run(state, jobs[i])


class Reordered(Backend):
    """Workers that finish out of order: the jobs run here, in `order` (job indices; CTRL_C: a
    Ctrl-C comes then), each as its result is handed back."""

    def __init__(self, order):
        self.order = order

    def default_workers(self) -> int:
        return 2

    def pool(self, setup, payload, *, files=None, workers, describe=None):
        return _ReorderedPool(self.order, setup, payload, files=files or {}, workers=workers,
                              describe=describe)


def _counts(report):
    """The report without its wall time (which no two runs share)."""
    return {k: v for k, v in report.asdict().items() if k != "wall_time_s"}


def test_a_second_collect_onto_the_same_file_never_duplicates_a_seed(tmp_path, scenario,
                                                                     quick_demos):
    asked, *_ = quick_demos
    out = tmp_path / "demos.h5"
    collect.Collect("human", scenario, scenario_name="Default", n=3, seed=0, out=out,
                    progress=False, processes=1)
    before = out.read_bytes()
    with pytest.raises(ValueError, match=r"seeds 0, 1, 2 .*collect with --seed 3"):
        collect.Collect("human", scenario, scenario_name="Default", n=3, seed=0, out=out,
                        progress=False, processes=1)
    with pytest.raises(ValueError, match=r"seeds 2 \(1 of those asked for\)"):
        collect.Collect("human", scenario, scenario_name="Default", n=2, seed=2, out=out,
                        progress=False, processes=1)
    assert out.read_bytes() == before and asked == [0, 1, 2]  # refused before simulating
    collect.Collect("human", scenario, scenario_name="Default", n=2, seed=3, out=out,
                    progress=False, processes=1)
    # Other sources and scenarios have their own seeds.
    collect.Collect("spacemouse", scenario, scenario_name="Default", n=1, seed=0, out=out,
                    progress=False, processes=1)
    collect.Collect("human", scenario, scenario_name="Shift", n=1, seed=0, out=out,
                    progress=False, processes=1)
    seeds = [(t.source, t.scenario, t.seed) for t in read_dataset(out, load_raw=False)]
    assert len(seeds) == len(set(seeds)) == 7


def test_an_output_that_is_not_a_dataset_is_refused_before_any_demo(tmp_path, scenario,
                                                                    quick_demos):
    asked, *_ = quick_demos
    out = tmp_path / "notes.h5"
    out.write_text("my notes")
    with pytest.raises(DatasetError, match="notes.h5"):
        collect.Collect("human", scenario, scenario_name="Default", n=2, seed=0, out=out,
                        progress=False, processes=1)
    assert asked == [] and out.read_text() == "my notes"


def test_an_interrupted_collect_keeps_every_finished_demo_and_no_temporary(tmp_path, scenario,
                                                                           quick_demos):
    asked, interrupt_at, *_ = quick_demos
    interrupt_at.add(4)
    out = tmp_path / "demos.h5"
    with pytest.raises(KeyboardInterrupt):
        collect.Collect("human", scenario, scenario_name="Default", n=8, seed=0, out=out,
                        flush_every=10, progress=False, processes=1)
    assert [t.seed for t in read_dataset(out, load_raw=False)] == [0, 1, 2, 3]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demos.h5"]


def test_results_out_of_order_give_the_serial_demos_flushes_and_counts(tmp_path, scenario,
                                                                      quick_demos, appends):
    """usable_only: seed 1 fails, the third usable demo is seed 3; seed 4 (run ahead, and
    finished first) raises, but a serial run never gets to it: neither does this one."""
    asked, _, error_at, fail_at = quick_demos
    fail_at.add(1)
    error_at.add(4)
    kwargs = dict(scenario_name="Default", n=3, seed=0, usable_only=True, flush_every=2,
                  progress=False)
    serial = collect.Collect("human", scenario, out=tmp_path / "serial.h5", processes=1, **kwargs)
    assert asked == [0, 1, 2, 3] and appends == [[0, 2], [3]]
    asked.clear(), appends.clear()
    ahead = collect.Collect("human", scenario, out=tmp_path / "ahead.h5",
                            backend=Reordered([4, 1, 0, 3, 5, 2, 6, 7, 8]), **kwargs)
    assert asked == [1, 0, 3, 5, 2] and appends == [[0, 2], [3]]
    assert _counts(ahead) == _counts(serial)
    assert _counts(serial)["outcomes"] == {"success": 3, "failure": 1}
    assert ([t.seed for t in read_dataset(tmp_path / "ahead.h5", load_raw=False)]
            == [t.seed for t in read_dataset(tmp_path / "serial.h5", load_raw=False)]
            == [0, 2, 3])


def test_a_demo_error_is_raised_in_seed_order_after_the_demos_before_it(tmp_path, scenario,
                                                                        quick_demos):
    _, _, error_at, _ = quick_demos
    error_at.add(2)
    for name, how in (("serial", {"processes": 1}),
                      ("reordered", {"backend": Reordered([3, 2, 1, 0])})):
        out = tmp_path / f"{name}.h5"
        with pytest.raises(ValueError, match="demo seed 2 went wrong"):
            collect.Collect("human", scenario, scenario_name="Default", n=4, seed=0, out=out,
                            progress=False, **how)
        assert [t.seed for t in read_dataset(out, load_raw=False)] == [0, 1], name


def test_a_ctrl_c_keeps_the_finished_demos_up_to_the_first_gap(tmp_path, scenario, quick_demos):
    """Seeds 0, 2 and 3 finished, 1 had not: only 0 is written (nothing after a gap)."""
    out = tmp_path / "demos.h5"
    with pytest.raises(KeyboardInterrupt):
        collect.Collect("human", scenario, scenario_name="Default", n=6, seed=0, out=out,
                        progress=False, backend=Reordered([0, 2, 3, CTRL_C]))
    assert [t.seed for t in read_dataset(out, load_raw=False)] == [0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demos.h5"]


def test_processes_must_be_positive(tmp_path, scenario, quick_demos):
    asked, *_ = quick_demos
    with pytest.raises(ValueError, match="processes: must be >= 1, got 0"):
        collect.Collect("human", scenario, scenario_name="Default", n=2, seed=0,
                        out=tmp_path / "demos.h5", progress=False, processes=0)
    assert asked == [] and not (tmp_path / "demos.h5").exists()


def _same_bytes(a, b) -> None:
    for name in ARRAY_FIELDS + ("calibration",):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), name
    for name in ("pose_times", "poses", "tactile_times", "tactile_images", "audio"):
        assert getattr(a.raw, name).tobytes() == getattr(b.raw, name).tobytes(), name
    assert (a.source, a.outcome, a.scenario, a.seed) == (b.source, b.outcome, b.scenario, b.seed)


@pytest.mark.slow
def test_two_worker_processes_collect_the_serial_demos_byte_for_byte(tmp_path, scenario):
    """Real demos, usable_only: seeds 10 to 13, of which 11 (a careless one) and 12 (a nominal
    one whose slide jammed) fail; two workers start seed 14 ahead, and it is dropped."""
    mix = HumanDemoConfig(**collect.PAPER_MIX)
    assert [DemoKind(s, mix) for s in (10, 11, 12, 13)] == ["nominal", "careless", "nominal",
                                                            "nominal"]
    reports, trajectories = {}, {}
    for processes in (1, 2):
        out = tmp_path / f"p{processes}.h5"
        reports[processes] = collect.Collect("human", scenario, scenario_name="Default", n=2,
                                             seed=10, out=out, human=mix, usable_only=True,
                                             progress=False, processes=processes)
        trajectories[processes] = read_dataset(out)
    assert _counts(reports[2]) == _counts(reports[1])
    assert reports[1].n == 4 and reports[1].outcomes == {"success": 2, "failure": 2}
    assert [t.seed for t in trajectories[2]] == [t.seed for t in trajectories[1]] == [10, 13]
    for a, b in zip(trajectories[1], trajectories[2]):
        _same_bytes(a, b)
