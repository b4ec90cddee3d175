"""Where episodes run (mimictouch_drake/backends): Ray actors give the local worker processes'
outcomes row for row and the same replay buffer, a job whose worker died is run again (once per
seed in the result, and said so), SIGTERM leaves no worker behind, and --backend ray without Ray
installed says how to install it. Ray runs on one local 2-CPU instance per module, which
listens on 127.0.0.1 only."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from mimictouch_drake.backends.backend import MAX_TRIES
from mimictouch_drake.backends.local import LocalBackend

# The local pool's worker processes import this module to run its jobs: its other imports are
# made where they are used, so that they start quickly.


@pytest.fixture(scope="module")
def ray_instance():
    """A local Ray instance of 2 CPUs on the loopback interface (this module's functions are sent
    to its workers by value: they cannot import a test module)."""
    from mimictouch_drake.backends.ray_cluster import LOOPBACK_ONLY

    os.environ[LOOPBACK_ONLY] = "0"  # before ray is imported
    import ray
    from ray import cloudpickle

    module = sys.modules[__name__]
    cloudpickle.register_pickle_by_value(module)
    ray.init(num_cpus=2, include_dashboard=False, logging_level="WARNING")
    try:
        assert {n["NodeManagerAddress"] for n in ray.nodes()} == {"127.0.0.1"}
        yield ray
    finally:
        ray.shutdown()
        cloudpickle.unregister_pickle_by_value(module)


def _backend(kind):
    from mimictouch_drake.backends.ray_cluster import RayBackend

    return LocalBackend() if kind == "local" else RayBackend()


# A pool's setup and job: the job of index 1 kills its worker's process the first time it runs.
def _read_shipped(marker: str, files: dict[str, str]) -> dict:
    return {"marker": marker, "path": files["data"], "data": Path(files["data"]).read_bytes()}


def _dies_once(state: dict, job: int) -> tuple:
    if job == 1 and not os.path.exists(state["marker"]):
        Path(state["marker"]).write_text("died once")
        os.kill(os.getpid(), signal.SIGKILL)
    time.sleep(0.3)  # the other worker is still busy when job 1's dies
    return job, state["data"], state["path"]


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["local", "ray"])
def test_a_job_whose_worker_died_is_run_again_and_the_files_reach_the_workers(
        kind, tmp_path, request, caplog):
    if kind == "ray":
        request.getfixturevalue("ray_instance")
    data = tmp_path / "library.npz"
    data.write_bytes(b"\x00bytes of a library\xff")
    marker = tmp_path / "died"
    with _backend(kind).pool(_read_shipped, str(marker), files={"data": str(data)}, workers=2,
                             describe=lambda job: f"job {job}") as pool:
        results = pool.map(_dies_once, range(4))
    assert marker.exists()  # a worker did die
    assert [r[0] for r in results] == [0, 1, 2, 3]  # every job once, in order
    assert all(r[1] == data.read_bytes() for r in results)
    if kind == "ray":  # the actors read copies sent as bytes, not the driver's path
        assert {r[2] for r in results}.isdisjoint({str(data)})
    assert 1 in {r.index for r in pool.retries} and len(pool.retries) <= 2
    assert "job 1: its worker died" in caplog.text and f"of {MAX_TRIES}" in caplog.text


# Job 1 says it runs, then runs long and marks its end; job 0 ends once job 1 runs.
def _folder(folder: str, files: dict[str, str]) -> Path:
    return Path(folder)


def _one_long_job(folder: Path, job: int) -> int:
    if job == 1:
        (folder / "running").write_text(str(os.getpid()))
        time.sleep(60)
        (folder / "ended").write_text("")
    while not (folder / "running").exists():
        time.sleep(0.05)
    return job


def test_leaving_the_local_results_early_stops_the_jobs_still_running(tmp_path):
    with LocalBackend().pool(_folder, str(tmp_path), workers=2) as pool:
        results = pool.results(_one_long_job, [0, 1])
        assert next(results) == (0, 0)
        results.close()  # job 1 is not wanted: its worker process is stopped now
        worker = int((tmp_path / "running").read_text())
        with pytest.raises(ProcessLookupError):
            os.kill(worker, 0)
        assert list(pool.results(_one_long_job, [0])) == [(0, 0)]  # new processes run on
    assert not (tmp_path / "ended").exists()


def _where(folder: Path, job: int) -> dict:
    return {"cwd": os.getcwd(), "mark": os.environ.get("MIMICTOUCH_POOL_MARK"),
            "server": os.getppid(), "preloaded": "mimictouch_drake.eval.rollouts" in sys.modules}


def test_local_workers_fork_from_one_preloaded_server_in_the_pools_directory_and_environment(
        tmp_path, monkeypatch):
    """A later pool's workers start at once (the fork server imported Drake, torch and the worker
    modules), yet each sees the directory and environment of when its pool opened."""
    from mimictouch_drake.backends.local import StartMethod

    if StartMethod() != "forkserver":
        pytest.skip("this platform has no fork server: the workers are spawned")
    with LocalBackend().pool(_folder, str(tmp_path), workers=2) as pool:
        first = pool.map(_where, range(2))
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MIMICTOUCH_POOL_MARK", "second pool")
    start = time.perf_counter()
    with LocalBackend().pool(_folder, str(tmp_path), workers=2) as pool:
        second = pool.map(_where, range(2))
    seconds = time.perf_counter() - start
    assert [r["cwd"] for r in second] == [str(tmp_path)] * 2
    assert [r["mark"] for r in second] == ["second pool"] * 2
    assert all(r["mark"] is None for r in first) and all(r["cwd"] != str(tmp_path) for r in first)
    assert {r["server"] for r in first + second} != {os.getpid()}  # forked by the server
    assert len({r["server"] for r in first + second}) == 1
    assert all(r["preloaded"] for r in first + second)
    assert seconds < 1.5, f"a second pool took {seconds:.2f} s to run two jobs"  # spawned: 3-4 s


_OWNER_SCRIPT = """
import os, sys, time
from pathlib import Path


def setup(folder, files):
    return folder


def sleep(folder, job):
    Path(folder, f"worker{job}").write_text(str(os.getpid()))
    time.sleep(120)
    return job


if __name__ == "__main__":
    from mimictouch_drake.backends.local import LocalBackend

    with LocalBackend().pool(setup, sys.argv[1], workers=2) as pool:
        pool.map(sleep, range(2))
"""


@pytest.mark.slow
def test_local_workers_end_soon_after_their_pool_s_owner_is_killed_outright(tmp_path):
    """SIGKILL gives the owner no chance to stop its workers: they end by themselves within a
    few seconds, and so does the fork server they kept alive."""
    script = tmp_path / "owner.py"
    script.write_text(_OWNER_SCRIPT)
    owner = subprocess.Popen([sys.executable, str(script), str(tmp_path)],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 90
    files = [tmp_path / "worker0", tmp_path / "worker1"]
    while not all(f.exists() for f in files) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert all(f.exists() for f in files), "the workers never ran their jobs"
    time.sleep(0.2)
    workers = {int(f.read_text()) for f in files}
    server = {int(Path(f"/proc/{w}/stat").read_text().rsplit(")", 1)[1].split()[1])
              for w in workers}
    owner.kill()
    owner.wait(timeout=10)
    deadline = time.monotonic() + 10
    while (workers | server) & _all_live() and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not (workers | server - {os.getpid()}) & _all_live(), "processes outlived the owner"


_HALF_WRITTEN_SCRIPT = """
import os, struct, sys, time


def setup(payload, files):
    return payload


def job(state, k):
    if k == 1:
        time.sleep(120)
    return k


if __name__ == "__main__":
    from mimictouch_drake.backends.local import LocalBackend

    with LocalBackend().pool(setup, None, workers=2) as pool:
        results = pool.results(job, range(2))
        assert next(results) == (0, 0)
        # What a worker killed while writing a large result leaves: a header promising 1 MB and
        # ten bytes of it. The executor's manager thread starts reading it and waits for the rest.
        writer = pool._executor._result_queue._writer
        os.write(writer.fileno(), struct.pack("!i", 1_000_000) + bytes(10))
        time.sleep(0.5)
        results.close()  # the caller leaves early: the pool stops its workers
    print("done", flush=True)
"""


@pytest.mark.slow
def test_a_pool_stopped_while_a_result_is_half_written_still_lets_its_program_exit(tmp_path):
    """Seen once in CI: the whole suite passed, then the interpreter waited forever at exit for
    an executor's manager thread stuck reading half a message from a terminated worker."""
    script = tmp_path / "half_written.py"
    script.write_text(_HALF_WRITTEN_SCRIPT)
    run = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.strip() == "done"


def test_asking_for_ray_without_ray_installed_says_how_to_install_it(tmp_path, monkeypatch,
                                                                     capsys):
    from mimictouch_drake.backends.factory import MakeBackend
    from mimictouch_drake.cli import main

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now fails
    with pytest.raises(RuntimeError, match=r"pip install 'mimictouch_drake\[ray\]'"):
        MakeBackend("ray")
    out = tmp_path / "outcomes.csv"
    assert main(["evaluate", "--policy", "scripted", "--n", "1", "--backend", "ray",
                 "--csv", str(out)]) == 1
    err = capsys.readouterr().err
    assert "needs Ray" in err and "pip install 'mimictouch_drake[ray]'" in err
    assert not out.exists()
    assert main(["evaluate", "--policy", "scripted", "--n", "1", "--ray_address", "auto",
                 "--csv", str(out)]) == 1
    assert "ray_address: only with the ray backend" in capsys.readouterr().err


# Rollouts ------------------------------------------------------------------------------------

SHORT = "{controller: {max_actions: 15}}"


@pytest.fixture(scope="module")
def demo(tmp_path_factory) -> Path:
    from test_rollouts import _descent, _trajectory  # a sibling test module's demo

    from mimictouch_drake.data.dataset import write_dataset

    return write_dataset(tmp_path_factory.mktemp("demo") / "demo.h5", [_trajectory(_descent())])


def _evaluate(demo: Path, csv_path: Path, *extra: str) -> int:
    from mimictouch_drake.cli import main

    return main(["evaluate", "--policy", "openloop", "--demo", str(demo), "--n", "4", "--seed",
                 "5", "--scenario_text", SHORT, "--csv", str(csv_path), *extra])


@pytest.fixture(scope="module")
def local_outcomes(demo, tmp_path_factory) -> Path:
    """The CSV of 4 open-loop rollouts in 2 local worker processes."""
    path = tmp_path_factory.mktemp("local") / "outcomes.csv"
    assert _evaluate(demo, path, "--processes", "2") == 0
    return path


def _rows(path: Path) -> list[dict]:
    return [{k: v for k, v in row.items() if k != "wall_time_s"}
            for row in csv.DictReader(open(path))]


@pytest.mark.slow
def test_evaluate_on_ray_gives_the_local_outcomes_row_for_row(ray_instance, demo, local_outcomes,
                                                              tmp_path):
    ray_csv = tmp_path / "ray.csv"
    assert _evaluate(demo, ray_csv, "--processes", "2", "--backend", "ray") == 0
    local = _rows(local_outcomes)
    assert [int(r["seed"]) for r in local] == [5, 6, 7, 8]
    assert len({r["lateral_offset_m"] for r in local}) == 4  # the seeds are really used
    assert _rows(ray_csv) == local


def _descendants(pid: int) -> set[int]:
    """The live processes below `pid` (from /proc), zombies left out."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[0] != "Z":
            children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    found, todo = set(), [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.add(child)
            todo.append(child)
    return found


def _running_rollouts(pid: int) -> list[int]:
    """Ray workers below `pid` that are running a job right now (Ray names the process so)."""
    found = []
    for child in _descendants(pid):
        try:
            if Path(f"/proc/{child}/cmdline").read_bytes().startswith(b"ray::_Worker.run"):
                found.append(child)
        except OSError:
            pass
    return found


@pytest.mark.slow
def test_a_ray_worker_killed_mid_rollout_still_gives_every_seed_once(ray_instance, demo,
                                                                   local_outcomes, caplog,
                                                                   scenario_file):
    from mimictouch_drake.backends.ray_cluster import RayBackend
    from mimictouch_drake.eval.rollouts import Evaluate, ReadOutcomesCsv
    from mimictouch_drake.policies.factory import PolicySpec
    from mimictouch_drake.scenario import LoadScenario

    killed = []

    def kill_one_running_worker():
        deadline = time.monotonic() + 120
        while not killed and time.monotonic() < deadline:
            running = _running_rollouts(os.getpid())
            if running:
                os.kill(running[0], signal.SIGKILL)
                killed.append(running[0])
            time.sleep(0.1)

    killer = threading.Thread(target=kill_one_running_worker, daemon=True)
    killer.start()
    scenario = LoadScenario(filename=scenario_file, scenario_name="Default", scenario_text=SHORT)
    evaluation = Evaluate(scenario, PolicySpec("openloop", demo=str(demo)), n=4, seed=5,
                          processes=2, progress=False, backend=RayBackend())
    killer.join(timeout=5)
    assert killed, "no worker was seen running a rollout"
    assert [o.seed for o in evaluation.outcomes] == [5, 6, 7, 8]
    assert evaluation.outcomes == ReadOutcomesCsv(local_outcomes)
    assert len(evaluation.retried) == 1 and evaluation.retried[0] in (5, 6, 7, 8)
    assert f"rollout seed {evaluation.retried[0]}: its worker died" in caplog.text


@pytest.mark.slow
def test_sigterm_ends_a_ray_evaluation_with_its_workers_and_its_ray_instance(demo, tmp_path):
    command = [sys.executable, "-m", "mimictouch_drake.cli", "evaluate", "--policy", "openloop",
               "--demo", str(demo), "--n", "8", "--processes", "2", "--backend", "ray",
               "--csv", str(tmp_path / "outcomes.csv")]
    parent = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while (len(_running_rollouts(parent.pid)) < 2 and time.monotonic() < deadline
               and parent.poll() is None):
            time.sleep(0.2)
        assert len(_running_rollouts(parent.pid)) == 2, "the Ray workers never ran rollouts"
        below = _descendants(parent.pid)  # the workers, the raylet, the GCS, Ray's agents
        parent.send_signal(signal.SIGTERM)
        assert parent.wait(timeout=60) == 128 + signal.SIGTERM
        deadline = time.monotonic() + 30
        while below & _all_live() and time.monotonic() < deadline:
            time.sleep(0.5)
        left = sorted(p for p in below if p in _all_live())
        assert not left, f"processes {left} of the Ray run outlived it"
    finally:
        if parent.poll() is None:
            parent.kill()


def _all_live() -> set[int]:
    live = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            if stat.read_text().rsplit(")", 1)[1].split()[0] != "Z":
                live.add(int(stat.parent.name))
        except OSError:
            pass
    return live


# Residual SAC ---------------------------------------------------------------------------------

def _train(out: Path, *extra: str) -> int:
    from mimictouch_drake.cli import main

    return main(["train-residual", "--base", "scripted", "--encoders", "random-cpu-0",
                 "--scenario_name", "Shift", "--scenario_text", "{controller: {max_actions: 4}}",
                 "--out", str(out), "--episodes", "2", "--episodes_per_iteration", "2",
                 "--seed_episodes", "2", "--eval_episodes", "2", "--eval_every", "2",
                 "--batch_size", "8", "--critic_burn_in_updates", "2", "--no_progress",
                 "--json", *extra])


@pytest.mark.slow
def test_train_residual_collecting_on_ray_fills_the_replay_buffer_as_local_collectors_do(
        ray_instance, tmp_path, capsys):
    import numpy as np
    import torch

    local, on_ray = tmp_path / "local", tmp_path / "ray"
    assert _train(local, "--processes", "1") == 0
    assert _train(on_ray, "--processes", "2", "--backend", "ray") == 0
    summaries = [json.loads(line) for line in capsys.readouterr().out.splitlines()
                 if line.startswith("{")]
    assert [s["episodes"] for s in summaries] == [2, 2]
    chunks = sorted(p.name for p in (local / "buffer").iterdir())
    assert chunks == ["iteration_00000.npz", "iteration_00001.npz"]
    assert sorted(p.name for p in (on_ray / "buffer").iterdir()) == chunks
    for name in chunks:
        with np.load(local / "buffer" / name) as a, np.load(on_ray / "buffer" / name) as b:
            assert sorted(a.files) == sorted(b.files) and int(a["count"]) == 2
            for key in a.files:
                np.testing.assert_array_equal(a[key], b[key], err_msg=f"{name}: {key}")
    trained = [torch.load(d / "residual.pt", weights_only=False)["actor"]["state_dict"]
               for d in (local, on_ray)]
    assert all(torch.equal(trained[0][k], trained[1][k]) for k in trained[0])


def test_a_run_gets_the_workers_it_asks_for_never_more_than_its_jobs():
    from mimictouch_drake.backends.backend import CheckProcesses
    from mimictouch_drake.backends.local import LocalBackend

    backend = LocalBackend()
    assert backend.workers(None, 100) == backend.default_workers() == (os.cpu_count() or 1)
    assert backend.workers(3, 100) == 3 and backend.workers(8, 2) == 2
    assert backend.workers(None, 1) == 1
    for bad in (0, -2):
        with pytest.raises(ValueError, match=f"processes: must be >= 1, got {bad}"):
            backend.workers(bad, 4)
        with pytest.raises(ValueError, match=f"processes: must be >= 1, got {bad}"):
            CheckProcesses(bad)
    CheckProcesses(None)
