"""Rollouts: the open-loop baseline, the Wilson interval, parallel = serial, same seed = same
result."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator

from mimictouch_drake.actions import DeltaPoseBetween
from mimictouch_drake.data.dataset import Trajectory, write_dataset
from mimictouch_drake.eval.rollouts import (Evaluate, EvaluateSettings, FailureReason,
                                            ReadOutcomesCsv, RolloutScenario)
from mimictouch_drake.eval.shifts import EvaluateShifts
from mimictouch_drake.policies.factory import PolicySpec
from mimictouch_drake.policies.open_loop import OpenLoopPolicy
from mimictouch_drake.scenario import LoadScenario
from mimictouch_drake.success import InsertionOutcome
from mimictouch_drake.world import StartPose


def _trajectory(poses, rate_hz=15.0) -> Trajectory:
    T = len(poses)
    X = np.stack([p.GetAsMatrix4() for p in poses])
    actions = np.zeros((T, 6))
    for k in range(T - 1):
        actions[k] = DeltaPoseBetween(poses[k], poses[k + 1])
    return Trajectory(time=np.arange(T) / rate_hz, X_WE=X, tactile=np.zeros((T, 4, 4, 3), np.uint8),
                      audio=np.zeros((T, 8), np.float32), action=actions,
                      serial=np.arange(T, dtype=np.int64), phase=np.zeros(T, np.int8),
                      source="human", outcome="success", scenario="Default", seed=0,
                      rate_hz=rate_hz)


def _descent(n=12, step=0.004) -> list[RigidTransform]:
    """A demo going down and a little sideways, turning a little about z."""
    X0 = RigidTransform(RollPitchYaw(np.pi, 0, 0), [0.5, 0.0, 0.22])
    return [RigidTransform(RollPitchYaw(np.pi, 0, 0.01 * k),
                           X0.translation() + [0.001 * k, 0, -step * k]) for k in range(n)]


def test_open_loop_policy_replays_one_action_per_step_then_zeros():
    traj = _trajectory(_descent(n=5))
    policy = OpenLoopPolicy.FromTrajectory(traj)
    simulator = Simulator(policy)
    context = simulator.get_mutable_context()
    policy.get_input_port(0).FixValue(context, RigidTransform([9.0, 9.0, 9.0]))  # never read
    simulator.Initialize()
    seen = []
    for k in range(7):
        simulator.AdvanceTo((k + 0.5) / 15.0)
        seen.append(policy.GetOutputPort("action").Eval(context).copy())
    np.testing.assert_array_equal(np.array(seen[:5]), traj.action)
    np.testing.assert_array_equal(np.array(seen[5:]), np.zeros((2, 6)))
    # A reset context replays from the start.
    context.SetTime(0.0)
    context.SetDiscreteState(policy.CreateDefaultContext().get_discrete_state())
    simulator.Initialize()
    simulator.AdvanceTo(0.5 / 15.0)
    np.testing.assert_array_equal(policy.GetOutputPort("action").Eval(context), traj.action[0])


def test_open_loop_policy_refuses_another_rate_and_bad_actions():
    with pytest.raises(ValueError, match="5.0 Hz"):
        OpenLoopPolicy.FromTrajectory(_trajectory(_descent(n=4), rate_hz=5.0))
    with pytest.raises(ValueError, match=r"\(T, 6\)"):
        OpenLoopPolicy(actions=np.zeros((4, 3)))
    with pytest.raises(ValueError, match="finite"):
        OpenLoopPolicy(actions=np.full((2, 6), np.nan))


def test_failure_reasons_name_what_went_wrong():
    def reason(**kw):
        o = InsertionOutcome(**{"success": False, "peg_depth_m": 0.0, "lateral_offset_m": 0.0,
                                "in_grasp": True, "actions": 50, **kw})
        return FailureReason(o, hole_radius=0.02, success_depth=0.03, max_actions=100)

    assert reason(success=True, peg_depth_m=0.035) == "success"
    assert reason(in_grasp=False) == "peg moved in the grasp"
    assert reason(lateral_offset_m=0.03) == "missed the hole"
    assert reason(peg_depth_m=0.01) == "not deep enough"


def test_rollout_seeds_randomize_the_start(scenario_file):
    scenario = LoadScenario(filename=scenario_file, scenario_name="Default")
    starts = [StartPose(RolloutScenario(scenario, s).start).translation() for s in (7, 8, 7)]
    np.testing.assert_array_equal(starts[0], starts[2])
    assert np.linalg.norm(starts[0] - starts[1]) > 1e-3
    assert scenario.start.seed == 0  # the caller's scenario is left as it was


def test_evaluate_refuses_bad_input(tmp_path, scenario_file):
    scenario = LoadScenario(filename=scenario_file, scenario_name="Default")
    with pytest.raises(ValueError, match="expected one of"):
        Evaluate(scenario, PolicySpec("vinn"), n=1, seed=0)
    with pytest.raises(ValueError, match="--demo"):
        Evaluate(scenario, PolicySpec("openloop"), n=1, seed=0)
    with pytest.raises(ValueError, match="does not exist"):
        Evaluate(scenario, PolicySpec("openloop", demo=str(tmp_path / "none.h5")), n=1, seed=0)
    with pytest.raises(ValueError, match="--encoders"):
        Evaluate(scenario, PolicySpec("knn", library=str(tmp_path / "lib")), n=1, seed=0)
    demo = write_dataset(tmp_path / "demo.h5", [_trajectory(_descent())])
    with pytest.raises(ValueError, match="n: the number of rollouts"):
        Evaluate(scenario, PolicySpec("openloop", demo=str(demo)), n=0, seed=0)
    with pytest.raises(ValueError, match="no demo_index 3"):
        Evaluate(scenario, PolicySpec("openloop", demo=str(demo), demo_index=3), n=1, seed=0,
                 processes=1, progress=False)
    with pytest.raises(ValueError, match=r"directions: \['\+z'\] not among"):
        EvaluateShifts(PolicySpec("openloop", demo=str(demo)), n=1, seed=0,
                       directions=("+x", "+z"), scenario_file=scenario_file)


@pytest.mark.slow
def test_settings_side_by_side_are_their_own_evaluations_and_each_resumes(tmp_path,
                                                                           scenario_file):
    """One pool for two settings (the pipeline's Default and Shift columns): each setting's
    outcomes are those of its own serial evaluation, and its CSV resumes on its own."""
    short = "{controller: {max_actions: 15}}"
    nominal, shifted = (LoadScenario(filename=scenario_file, scenario_name=name,
                                     scenario_text=short) for name in ("Default", "Shift"))
    demo = write_dataset(tmp_path / "demo.h5", [_trajectory(_descent())])
    spec = PolicySpec("openloop", demo=str(demo))
    both = EvaluateSettings({"nominal": nominal, "shift": shifted}, spec,
                            n={"nominal": 2, "shift": 1}, seed=3, processes=2,
                            csv_paths={"shift": tmp_path / "shift.csv"}, progress=False)
    assert both["nominal"].outcomes == Evaluate(nominal, spec, n=2, seed=3, processes=1,
                                                progress=False).outcomes
    assert both["shift"].outcomes == Evaluate(shifted, spec, n=1, seed=3, processes=1,
                                              progress=False).outcomes
    # the same start, the hole 8 mm away: a mixed-up setting would show here
    assert abs(both["nominal"].outcomes[0].lateral_offset_m
               - both["shift"].outcomes[0].lateral_offset_m) > 0.003
    assert ReadOutcomesCsv(tmp_path / "shift.csv") == both["shift"].outcomes
    more = EvaluateSettings({"shift": shifted}, spec, n=2, seed=3, processes=1,
                            csv_paths={"shift": tmp_path / "shift.csv"}, progress=False)["shift"]
    assert more.outcomes[0] == both["shift"].outcomes[0] and [o.seed for o in more.outcomes] == [3, 4]
    with pytest.raises(ValueError, match="shift.csv holds the rollouts of another run"):
        EvaluateSettings({"shift": nominal}, spec, n=1, seed=3,
                         csv_paths={"shift": tmp_path / "shift.csv"})
    with pytest.raises(ValueError, match=r"n: expected a count for each of \['nominal', 'shift'\]"):
        EvaluateSettings({"nominal": nominal, "shift": shifted}, spec, n={"shift": 1}, seed=3)


@pytest.mark.slow
def test_parallel_rollouts_equal_serial_ones_and_the_csv_holds_them(tmp_path, scenario_file):
    scenario = LoadScenario(filename=scenario_file, scenario_name="Default",
                            scenario_text="{controller: {max_actions: 15}}")
    demo = write_dataset(tmp_path / "demo.h5", [_trajectory(_descent())])
    spec = PolicySpec("openloop", demo=str(demo))
    serial = Evaluate(scenario, spec, n=2, seed=5, processes=1, progress=False)
    parallel = Evaluate(scenario, spec, n=2, seed=5, processes=2, csv_path=tmp_path / "out.csv",
                        progress=False)
    assert [o.seed for o in parallel.outcomes] == [5, 6]
    assert parallel.outcomes == serial.outcomes  # every field but the wall time
    # Different starts end in different places: the seeds are really used.
    assert serial.outcomes[0].lateral_offset_m != serial.outcomes[1].lateral_offset_m
    rows = list(csv.DictReader(open(tmp_path / "out.csv")))
    assert [int(r["seed"]) for r in rows] == [5, 6]
    assert [float(r["peg_depth_m"]) for r in rows] == [o.peg_depth_m for o in serial.outcomes]
    assert {r["reason"] for r in rows} <= {"success", "missed the hole", "not deep enough",
                                           "peg moved in the grasp"}
    summary = parallel.summary()
    assert summary["n"] == 2 and summary["successes"] == 0
    assert summary["ci_low"] == 0.0 and 0 < summary["ci_high"] < 1


def test_evaluate_command_prints_the_summary_as_json_and_writes_the_csv(tmp_path, capsys):
    import json

    from mimictouch_drake.cli import main

    demo = write_dataset(tmp_path / "demo.h5", [_trajectory(_descent())])
    out = tmp_path / "outcomes.csv"
    code = main(["evaluate", "--policy", "openloop", "--demo", str(demo), "--n", "1",
                 "--seed", "2", "--processes", "1", "--csv", str(out), "--json",
                 "--scenario_text", "{controller: {max_actions: 6}}"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(summary) == {"successes", "n", "success_rate", "ci_low", "ci_high", "wall_time_s"}
    assert summary["n"] == 1 and summary["successes"] == 0
    assert [r["seed"] for r in csv.DictReader(open(out))] == ["2"]
    assert main(["evaluate", "--policy", "knn", "--n", "1", "--csv", str(tmp_path / "k.csv")]) == 1
    assert "--library" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # no silent ./rollouts.csv: the user names the file
        main(["evaluate", "--policy", "scripted", "--n", "1"])
    assert "--csv" in capsys.readouterr().err


def test_an_interrupted_evaluation_keeps_its_rollouts_and_a_rerun_runs_only_the_rest(
        tmp_path, scenario_file, monkeypatch):
    import mimictouch_drake.eval.rollouts as rollouts

    scenario = LoadScenario(filename=scenario_file, scenario_name="Default",
                            scenario_text="{controller: {max_actions: 3}}")
    spec, out = PolicySpec("scripted"), tmp_path / "outcomes.csv"
    real, ran = rollouts.RolloutRunner.Run, []

    def interrupted_at_seed_2(runner, seed):
        if seed == 2:
            raise KeyboardInterrupt
        ran.append(seed)
        return real(runner, seed)

    monkeypatch.setattr(rollouts.RolloutRunner, "Run", interrupted_at_seed_2)
    with pytest.raises(KeyboardInterrupt):
        Evaluate(scenario, spec, n=4, seed=0, processes=1, csv_path=out, progress=False)
    kept = ReadOutcomesCsv(out)
    assert [o.seed for o in kept] == [0, 1] and ran == [0, 1]

    ran.clear()
    monkeypatch.setattr(rollouts.RolloutRunner, "Run",
                        lambda runner, seed: ran.append(seed) or real(runner, seed))
    evaluation = Evaluate(scenario, spec, n=4, seed=0, processes=1, csv_path=out, progress=False)
    assert ran == [2, 3]  # only the missing seeds
    assert [o.seed for o in evaluation.outcomes] == [0, 1, 2, 3]
    assert evaluation.outcomes[:2] == kept
    assert ReadOutcomesCsv(out) == evaluation.outcomes
    ran.clear()
    Evaluate(scenario, spec, n=4, seed=0, processes=1, csv_path=out, progress=False)
    assert ran == []  # a finished evaluation is only read back

    # Someone else's file is never overwritten.
    other = LoadScenario(filename=scenario_file, scenario_name="Shift",
                         scenario_text="{controller: {max_actions: 3}}")
    with pytest.raises(ValueError, match="another run .*scenario"):
        Evaluate(other, spec, n=1, seed=0, processes=1, csv_path=out, progress=False)
    foreign = tmp_path / "notes.csv"
    foreign.write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="not written by an evaluation"):
        Evaluate(scenario, spec, n=1, seed=0, processes=1, csv_path=foreign, progress=False)
    assert foreign.read_text() == "a,b\n1,2\n" and ReadOutcomesCsv(out) == evaluation.outcomes


def _live(pid: int) -> bool:
    """Whether process `pid` is running (a zombie has ended: it only waits to be reaped)."""
    from pathlib import Path

    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _workers(pid: int) -> set[int]:
    """Live multiprocessing workers of process `pid` (from /proc): its spawned children, or the
    children of its fork server (a forked worker keeps the server's command line)."""
    from pathlib import Path

    info = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            info[int(stat.parent.name)] = (int(fields[1]), (stat.parent / "cmdline").read_bytes())
        except OSError:
            continue
    servers = {p for p, (parent, cmd) in info.items() if parent == pid and b"forkserver" in cmd}
    return {p for p, (parent, cmd) in info.items() if _live(p) and (
        (parent == pid and b"spawn_main" in cmd) or parent in servers)}


@pytest.mark.slow
def test_sigterm_ends_an_evaluation_with_its_worker_processes(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    demo = write_dataset(tmp_path / "demo.h5", [_trajectory(_descent())])
    command = [sys.executable, "-m", "mimictouch_drake.cli", "evaluate", "--policy", "openloop",
               "--demo", str(demo), "--n", "8", "--processes", "2", "--csv",
               str(tmp_path / "outcomes.csv")]
    parent = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 90
    workers = set()
    while len(workers) < 2 and time.monotonic() < deadline and parent.poll() is None:
        time.sleep(0.2)
        workers = _workers(parent.pid)
    assert len(workers) == 2, "the worker processes never started"
    time.sleep(2.0)  # they are simulating now
    parent.send_signal(signal.SIGTERM)
    assert parent.wait(timeout=30) == 128 + signal.SIGTERM
    time.sleep(0.5)
    left = [pid for pid in workers if _live(pid)]
    assert not left, f"worker processes {left} outlived the evaluation"


def test_a_run_is_the_files_its_policy_reads_not_what_lies_beside_them(tmp_path, scenario_file):
    """Retrained encoders or a rebuilt library make another run; the encoders' config.json,
    rewritten by every (resumed) training call, does not (the pipeline's second run)."""
    import os

    from mimictouch_drake.eval.rollouts import _RunIdentity
    from mimictouch_drake.learning.encoders import ENCODERS_FILE

    scenario = LoadScenario(filename=scenario_file, scenario_name="Default")
    encoders, library = tmp_path / "encoders", tmp_path / "library.npz"
    encoders.mkdir()
    for path in (encoders / ENCODERS_FILE, encoders / "config.json", library):
        path.write_bytes(b"0")
    spec = PolicySpec("knn", library=str(library), encoders=str(encoders))
    first = _RunIdentity(scenario, spec)

    def touch(path):
        path.write_bytes(b"0")
        os.utime(path, ns=(path.stat().st_atime_ns, path.stat().st_mtime_ns + 10**9))

    touch(encoders / "config.json")
    assert _RunIdentity(scenario, spec) == first
    touch(encoders / ENCODERS_FILE)
    assert _RunIdentity(scenario, spec) != first
    second = _RunIdentity(scenario, spec)
    touch(library)
    assert _RunIdentity(scenario, spec) != second


def test_each_period_of_a_rollout_holds_exactly_one_policy_tick(scenario_file):
    """`InsertionEpisode.run` advances to k policy periods: the sum of k periods of 1/15 s drifts
    off the policy's event times (at step 34 it passed one, so that period held two ticks and a
    later one none), which a count of the controller's actions after each period shows."""
    from mimictouch_drake.policies.factory import MakePolicy
    from mimictouch_drake.scenario import RolloutScenario
    from mimictouch_drake.simulation import InsertionEpisode

    # Shift: the scripted insertion misses the hole, so the rollout runs to max_actions
    scenario = RolloutScenario(LoadScenario(filename=scenario_file, scenario_name="Shift",
                                            scenario_text="{controller: {max_actions: 90}}"), 0)
    episode = InsertionEpisode(scenario, policy=MakePolicy(PolicySpec("scripted"), scenario))
    counts = []
    result = episode.run(on_step=lambda: counts.append(episode.outcome().actions))
    assert not result.outcome.success
    assert counts == list(range(1, 92))  # the tick at t = 0 acts first; max_actions + 1 periods
