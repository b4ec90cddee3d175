"""The `mimictouch` command: what a user types and what they get back."""

import json
import shutil

import pytest

from mimictouch_drake.cli import main

KEYS = {"success", "peg_depth_m", "actions", "sim_time_s", "wall_time_s", "realtime_factor"}


def test_simulate_json_is_the_last_line(capsys, tmp_path):
    code = main(["simulate", "--scenario_name", "Default", "--duration", "0.4", "--json",
                 "--graphviz", str(tmp_path / "g.dot"), "--save-sensors", str(tmp_path / "s")])
    assert code == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    summary = json.loads(last)
    assert set(summary) == KEYS
    assert summary["sim_time_s"] == pytest.approx(0.4)
    assert summary["success"] is False  # 0.4 s is too short to insert
    assert "pose_target_integrator" in (tmp_path / "g.dot").read_text()
    assert (tmp_path / "s" / "microphone.wav").stat().st_size > 44
    assert len(list((tmp_path / "s" / "tactile").glob("*.png"))) == 6  # 0, 1/15, ..., 5/15 s


def test_simulate_records_a_replay(tmp_path, capsys):
    assert main(["simulate", "--duration", "0.2", "--record", str(tmp_path / "r.html")]) == 0
    html = (tmp_path / "r.html").read_text()
    assert "<html" in html.lower() and len(html) > 100_000


@pytest.mark.parametrize("suffix", [".dot", ".svg", ".png"])
def test_diagram_writes_a_picture(tmp_path, capsys, suffix):
    if suffix != ".dot" and shutil.which("dot") is None:
        pytest.fail("Graphviz's `dot` is missing: setup.sh installs Debian's graphviz")
    out = tmp_path / f"d{suffix}"
    assert main(["diagram", "--scenario_name", "Rigid", "--out", str(out)]) == 0
    data = out.read_bytes()
    assert {".dot": b"digraph", ".svg": b"<svg", ".png": b"\x89PNG"}[suffix] in data[:4096]


def test_bad_input_names_what_is_wrong(capsys, tmp_path):
    assert main(["simulate", "--scenario_text", "{robot: {gripper_force: -3}}"]) == 1
    assert "robot.gripper_force" in capsys.readouterr().err
    assert main(["diagram", "--scenario_name", "Nope", "--out", str(tmp_path / "x.dot")]) == 1
    assert "Nope" in capsys.readouterr().err
    assert main(["diagram", "--out", str(tmp_path / "x.gif")]) == 1
    assert "x.gif" in capsys.readouterr().err


@pytest.mark.parametrize("duration", ["nan", "inf", "-1", "0", "soon"])
def test_non_finite_or_non_positive_durations_are_refused(capsys, duration):
    for command in ("simulate", "sim-driver"):
        with pytest.raises(SystemExit) as info:
            main([command, "--duration", duration])
        assert info.value.code == 2
        assert "--duration" in capsys.readouterr().err


def test_collect_and_paper_sets_hand_their_processes_to_the_collection(tmp_path, monkeypatch,
                                                                        capsys):
    from mimictouch_drake.demos import collect

    out = tmp_path / "demos.h5"
    assert main(["collect", "--source", "human", "--n", "2", "--out", str(out),
                 "--processes", "0"]) == 1
    assert "processes: must be >= 1, got 0" in capsys.readouterr().err and not out.exists()
    asked = []

    def quick(*args, **kwargs):
        asked.append(kwargs["processes"])
        return collect.CollectionReport(n=1, usable=1, sim_time_s=30.0)

    monkeypatch.setattr(collect, "Collect", quick)
    assert main(["collect", "--source", "human", "--n", "1", "--out", str(out),
                 "--processes", "2"]) == 0
    assert main(["paper-sets", "--out_dir", str(tmp_path / "sets"), "--processes", "3"]) == 0
    assert main(["collect", "--source", "human", "--n", "1", "--out", str(out)]) == 0
    assert asked == [2, 3, 3, 3, None]  # paper-sets: one collection per set


def test_paper_sets_writes_the_three_sets(tmp_path, capsys):
    out = tmp_path / "sets"
    assert main(["paper-sets", "--out_dir", str(out), "--representation", "2", "--library", "1",
                 "--test", "1", "--json"]) == 0
    reports = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    from mimictouch_drake.data.dataset import read_dataset
    for name, n in (("representation", 2), ("library", 1), ("test", 1)):
        trajectories = read_dataset(out / f"{name}.h5", load_raw=False)
        assert len(trajectories) == n and all(t.source == "human" for t in trajectories)
        if name != "representation":
            assert all(t.outcome == "success" for t in trajectories)
    seeds = {t.seed for name in ("library", "test")
             for t in read_dataset(out / f"{name}.h5", load_raw=False)}
    assert len(seeds) == 2  # held-out demos come from other seeds than the library's
    assert reports["library"]["usable"] == 1
    assert main(["paper-sets", "--out_dir", str(out)]) == 1  # never overwrites
