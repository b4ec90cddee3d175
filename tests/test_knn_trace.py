"""The kNN rollout trace (eval/knn_trace.py): what it records is what the policy saw and chose,
its distances are the library's, split exactly by input, and tracing changes nothing."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from mimictouch_drake.data.dataset import write_dataset
from mimictouch_drake.eval.knn_trace import (PhaseMoments, ReadLibraryDemos, TraceCsv,
                                             TraceKnnRollout, WritePhaseFrames, WriteTracePlot)
from mimictouch_drake.eval.paper_figures import WriteSettingFrames
from mimictouch_drake.eval.rollouts import RunRollout
from mimictouch_drake.policies.factory import LoadEncoders, PolicySpec
from mimictouch_drake.policies.knn.keys import MODALITIES
from mimictouch_drake.policies.knn.library import DemoLibrary
from mimictouch_drake.scenario import LoadScenario


def test_phase_moments_are_where_each_phase_begins_or_lies():
    phases = np.array([0, 0, 0, 0, 0, 0, 1, 1, 2, 2, 2, 2, 3, 3, 3])
    assert PhaseMoments(phases) == {"approach": 3, "first contact": 6, "sliding": 10,
                                    "drop into the hole": 12, "inserted": 14}
    stuck = PhaseMoments(np.array([0, 0, 0, 0, 1, 2, 2, 1]))
    assert stuck["drop into the hole"] is None and stuck["inserted"] is None
    assert stuck["sliding"] == 6 and stuck["first contact"] == 4
    assert PhaseMoments(np.zeros(8, int))["first contact"] is None


@pytest.mark.slow
def test_the_trace_is_what_the_policy_saw_and_chose_split_by_input(tmp_path, scenario_file):
    from test_rollouts import _trajectory

    rng = np.random.default_rng(3)
    demos = []
    for n, step in ((10, 0.006), (12, 0.004)):
        # Going down from near the scenario's start, tilting a little (a library whose poses
        # do not tilt has no scale for the tilt).
        X0 = RigidTransform(RollPitchYaw(np.pi, 0, 0), [0.5, 0.0, 0.22])
        traj = _trajectory([RigidTransform(RollPitchYaw(np.pi + 0.01 * k, -0.005 * k, 0.01 * k),
                                           X0.translation() + [0.001 * k, 0, -step * k])
                            for k in range(n)])
        traj.tactile = rng.integers(0, 255, (n, 240, 320, 3), dtype=np.uint8)
        traj.audio = rng.normal(0, 0.01, (n, 22050)).astype(np.float32)
        traj.phase = np.minimum(np.arange(n) // 3, 3).astype(np.int8)
        demos.append(traj)
    demos_path = write_dataset(tmp_path / "demos.h5", demos)
    encoders = LoadEncoders("random-cpu-0")
    library = DemoLibrary.build(demos, encoders, k=3, weights=(1.0, 0.5, 2.0))
    library_path = library.save(tmp_path / "library.npz")
    scenario = LoadScenario(filename=scenario_file, scenario_name="Default",
                            scenario_text="{controller: {max_actions: 10}}")

    trace = TraceKnnRollout(scenario, library_path, "random-cpu-0", 4, demos_path=demos_path,
                            keep_audio=True)

    # Tracing changes nothing: the same outcome (and neighbour serials) as a plain rollout.
    plain = RunRollout(scenario, PolicySpec("knn", library=str(library_path),
                                            encoders="random-cpu-0"), 4)
    assert trace.outcome == plain
    assert len(trace.ticks) >= plain.actions >= 10 and trace.k == 3
    rows_of = {(int(i), int(s)): r for r, (i, s) in
               enumerate(zip(library.trajectory_ids, library.serials))}
    keys = {m: library.normalized_keys(m).astype(np.float64) for m in MODALITIES}
    for t in trace.ticks:
        assert abs(t.time_s - t.tick / 15.0) < 1e-9  # tick k is the query at t = k / rate
        # Each input's distance to every key, computed here in float64: the trace's neighbours
        # are the k nearest by their weighted sum, and its distances are theirs.
        parts = {m: np.linalg.norm(keys[m] - t.query[m], axis=1) for m in MODALITIES}
        total = sum(w * parts[m] for m, w in zip(MODALITIES, library.weights))
        rows = np.array([rows_of[(int(i), int(s))] for i, s in zip(t.trajectories, t.serials)])
        np.testing.assert_array_equal(np.sort(rows), np.sort(np.argsort(total)[:3]))
        np.testing.assert_allclose(t.distances, total[rows], atol=1e-5)
        for m in MODALITIES:
            np.testing.assert_allclose(t.parts[m], parts[m][rows], atol=1e-5)
            assert abs(t.nearest[m] - parts[m].min()) < 1e-5 * max(1.0, parts[m].min())
        np.testing.assert_allclose(
            sum(w * t.parts[m] for m, w in zip(MODALITIES, library.weights)), t.distances,
            rtol=1e-12)
        # The neighbours' phases are the demos' ground truth at those samples.
        assert list(t.neighbour_phases) == [demos[i].phase[s]
                                            for i, s in zip(t.trajectories, t.serials)]
    # The recorded frame and audio window are the ones the policy embedded at that tick.
    assert trace.audio.shape == (len(trace.ticks), 22050)
    for k in (0, 5, len(trace.ticks) - 1):
        y_T = encoders.embed_tactile(trace.images[k][None])[0]
        np.testing.assert_allclose(y_T / library.scales["tactile"], trace.ticks[k].query["tactile"],
                                   rtol=1e-5, atol=1e-6)
        y_A = encoders.embed_audio(trace.audio[k][None])[0]
        np.testing.assert_allclose(y_A / library.scales["audio"], trace.ticks[k].query["audio"],
                                   rtol=1e-5, atol=1e-6)
    # The peg starts above the hole, away from it, and out of contact.
    first = trace.ticks[0]
    assert first.phase == 0 and first.p_FB[2] > 0.05 and first.in_grasp

    lines = TraceCsv(trace).splitlines()
    assert len(lines) == len(trace.ticks) + 1 and lines[0].startswith("tick,time_s,phase")
    WriteTracePlot(trace, tmp_path / "trace.png")
    WritePhaseFrames([trace], demos[1], 1, demos, tmp_path / "frames.png")
    WriteSettingFrames(trace, "Default", tmp_path / "setting.png")
    for name in ("trace.png", "frames.png", "setting.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    # A dataset that is not the library's is refused, naming the trajectory.
    other = write_dataset(tmp_path / "other.h5", demos[:1] + [demos[0]])
    with pytest.raises(ValueError, match="trajectory 1"):
        ReadLibraryDemos(other, library)
