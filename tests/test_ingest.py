"""Real recordings: ArUco tracking on rendered frames, and ingesting a synthesized recording."""

import json
import math

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from synthetic_recordings import synthesize_recording

from mimictouch_drake.cli import main
from mimictouch_drake.data.dataset import read_dataset
from mimictouch_drake.demos import aruco
from mimictouch_drake.demos.alignment import interpolate_poses
from mimictouch_drake.demos.calibration import make_transform, transform_error
from mimictouch_drake.demos.ingest import MarkerNotFoundWarning, RecordingError, ingest_recording

INTRINSICS = aruco.CameraIntrinsics(fx=300.0, fy=300.0, cx=160.0, cy=120.0, marker_length_m=0.04)


def test_marker_poses_recovered_within_2mm_2deg():
    rng = np.random.default_rng(5)
    frames, truth = [], []
    for k in range(12):
        tilt = rng.normal(size=3)
        tilt *= np.deg2rad(rng.uniform(15, 35)) / np.linalg.norm(tilt)
        R = (Rotation.from_rotvec(tilt) * Rotation.from_euler("x", math.pi)).as_matrix()  # faces it
        X = make_transform(R, [rng.uniform(-0.03, 0.03), rng.uniform(-0.02, 0.02),
                               rng.uniform(0.15, 0.25)])
        image = aruco.render_marker_image(X, INTRINSICS)
        assert image.shape == (240, 320) and image.dtype == np.uint8
        frames.append((0.1 * k, image))
        truth.append(X)
    frames.append((5.0, np.full((240, 320), 110, np.uint8)))  # no marker in this one
    times, poses = aruco.estimate_marker_poses(frames, INTRINSICS)
    assert np.allclose(times, 0.1 * np.arange(12))
    for X, X_true in zip(poses, truth):
        dp, dr = transform_error(X, X_true)
        assert dp < 2e-3 and dr < 2.0


def test_ingest_synthesized_recording(tmp_path):
    truth = synthesize_recording(tmp_path / "rec", duration_s=3.0, spike_frames=(40, 100))
    traj = ingest_recording(tmp_path / "rec")
    traj.validate()
    # Camera 0..3 s, tactile 0..3 s, audio from -0.6 s: samples at 0, 1/15, ..., 3 s.
    assert len(traj) == 46
    assert traj.time[0] == 0.0 and traj.time[-1] == pytest.approx(3.0)
    assert traj.audio.shape == (46, 22050) and traj.tactile.shape == (46, 30, 40, 3)
    assert traj.tactile[:, 0, 0, 0].tolist() == list(range(46))  # frame k at k/15 s
    assert traj.source == "human" and traj.raw is not None and len(traj.raw.pose_times) == 181
    dp, dr = transform_error(traj.calibration, truth["X_robot_camera"])
    assert dp < 2e-3 and dr < 1.0  # from the six noisy pairs in calibration.json
    X_true = interpolate_poses(truth["camera_times"], truth["X_RF"], traj.time)
    errors = np.array([transform_error(a, b) for a, b in zip(traj.X_WE, X_true)])
    assert errors[:, 0].max() < 3e-3 and errors[:, 1].max() < 1.5  # spikes of 15 mm are gone


def test_missing_and_malformed_files_are_named(tmp_path):
    synthesize_recording(tmp_path / "rec", duration_s=0.6)
    (tmp_path / "rec" / "microphone.wav").unlink()
    with pytest.raises(RecordingError, match="missing microphone.wav"):
        ingest_recording(tmp_path / "rec")
    synthesize_recording(tmp_path / "rec2", duration_s=0.6)
    path = tmp_path / "rec2" / "gelsight_times.csv"
    lines = path.read_text().splitlines()
    lines[3] = "000002.png,0.13x"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(RecordingError, match=r"gelsight_times.csv: line 4: time_s: '0.13x' is not a"):
        ingest_recording(tmp_path / "rec2")
    lines[3] = "000002.png,0.01"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(RecordingError, match="line 4: time_s: 0.01 is not after"):
        ingest_recording(tmp_path / "rec2")
    meta = json.loads((tmp_path / "rec" / "meta.json").read_text())
    meta["outcome"] = "meh"
    (tmp_path / "rec" / "meta.json").write_text(json.dumps(meta))
    synthesize_recording(tmp_path / "rec3", duration_s=0.6)
    (tmp_path / "rec3" / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(RecordingError, match="meta.json: outcome"):
        ingest_recording(tmp_path / "rec3")


def test_frames_without_the_marker_are_reported(tmp_path):
    synthesize_recording(tmp_path / "rec", duration_s=0.8)
    blank = np.full((240, 320), 110, np.uint8)  # the hand hid the marker
    assert cv2.imwrite(str(tmp_path / "rec" / "camera" / "000010.png"), blank)
    with pytest.warns(MarkerNotFoundWarning, match="1 of 49 frames .*000010.png"):
        traj = ingest_recording(tmp_path / "rec")
    assert len(traj.raw.pose_times) == 48


def test_cli_ingest_appends_and_info_reports(tmp_path, capsys):
    synthesize_recording(tmp_path / "a", duration_s=0.8, seed=1)
    synthesize_recording(tmp_path / "b", duration_s=0.8, seed=2, outcome="failure")
    out = tmp_path / "d.h5"
    assert main(["ingest", str(tmp_path / "a"), "--out", str(out)]) == 0
    assert main(["ingest", str(tmp_path / "b"), "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["added"] == 1 and summary["trajectories"] == 2
    assert main(["dataset", "info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert info == {"trajectories": 2, "samples": 26, "rate_hz": 15.0, "audio_window_samples": 22050,
                    "audio_rate_hz": 44100.0, "by_source": {"human": 2},
                    "by_outcome": {"failure": 1, "success": 1}}
    assert [t.seed for t in read_dataset(out, load_raw=False)] == [1, 2]
    assert main(["dataset", "info", str(tmp_path / "nope.h5")]) == 1
    assert "nope.h5" in capsys.readouterr().err
    assert main(["ingest", str(tmp_path / "missing"), "--out", str(out)]) == 1
    assert "missing" in capsys.readouterr().err
