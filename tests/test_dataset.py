"""The HDF5 demonstration dataset: round trips, appending without loss, and errors that name things."""

import h5py
import numpy as np
import pytest

from mimictouch_drake.data import dataset_writing
from mimictouch_drake.data import schema as ds
from mimictouch_drake.data.dataset import (DatasetError, Trajectory, append_trajectories,
                                           dataset_info, read_dataset, read_successful,
                                           write_dataset)
from mimictouch_drake.data.raw_streams import RawStreams
from mimictouch_drake.demos.alignment import make_trajectory

FS = 44100.0


def make_raw(duration=1.2, seed=0, shape=(6, 8)):
    rng = np.random.default_rng(seed)
    pose_times = np.arange(0.0, duration + 1e-9, 1 / 60)
    poses = np.tile(np.eye(4), (len(pose_times), 1, 1))
    poses[:, 0, 3] = 0.1 * pose_times
    poses[:, 2, 3] = 0.3 - 0.05 * pose_times
    angle = 0.2 * pose_times
    poses[:, 0, 0], poses[:, 0, 1], poses[:, 1, 0], poses[:, 1, 1] = (
        np.cos(angle), -np.sin(angle), np.sin(angle), np.cos(angle))
    tactile_times = np.arange(0.0, duration + 1e-9, 1 / 15)
    images = rng.integers(0, 256, (len(tactile_times),) + shape + (3,), dtype=np.uint8)
    audio = rng.standard_normal(int(FS * (duration + 0.6))).astype(np.float32)
    return RawStreams(pose_times=pose_times, poses=poses, tactile_times=tactile_times,
                      tactile_images=images, audio=audio, audio_rate=FS, audio_start_time=-0.55)


def make_traj(seed=0, source="human", outcome="success", **kwargs):
    return make_trajectory(make_raw(seed=seed, **kwargs), source=source, outcome=outcome,
                           scenario="round_peg", seed=seed, calibration=np.eye(4),
                           phases=np.array([0, 1, 2, 3]), phase_times=np.array([0.0, 0.3, 0.6, 0.9]))


def assert_same(a: Trajectory, b: Trajectory, raw=True):
    for name in ds.ARRAY_FIELDS + ("calibration",):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and np.array_equal(x, y), name
    for name in ds.ATTR_FIELDS:
        assert getattr(a, name) == getattr(b, name), name
    if raw:
        for name in ("pose_times", "poses", "tactile_times", "tactile_images", "audio"):
            assert np.array_equal(getattr(a.raw, name), getattr(b.raw, name)), name
        assert a.raw.audio_rate == b.raw.audio_rate
        assert a.raw.audio_start_time == b.raw.audio_start_time


def test_round_trip_keeps_every_field(tmp_path):
    trajs = [make_traj(0), make_traj(1, source="spacemouse", outcome="failure")]
    path = write_dataset(tmp_path / "d.h5", trajs)
    back = read_dataset(path)
    assert len(back) == 2
    for a, b in zip(trajs, back):
        assert_same(a, b)
    assert back[0].phase.tolist()[:6] == [0, 0, 0, 0, 0, 1]  # 0.3 s is sample 4.5 -> label 1 from 5
    without_raw = read_dataset(path, load_raw=False)
    assert [t.raw for t in without_raw] == [None, None]
    for a, b in zip(trajs, without_raw):
        assert_same(a, b, raw=False)
    with h5py.File(path, "r") as f:
        assert f.attrs["format"] == "mimictouch_drake.dataset" and f.attrs["schema_version"] == 2
        assert sorted(f["trajectories"]) == ["000000", "000001"]
        g = f["trajectories/000000"]
        # Each frame and audio sample is stored once, in raw/; the samples index into it.
        assert "tactile" not in g and "audio" not in g
        assert g["tactile_frame"].dtype == np.int64 and g["audio_end"].dtype == np.int64
        assert g.attrs["audio_window_samples"] == 22050
        assert g["raw/tactile_images"].chunks[0] == 1
        assert g["raw/tactile_images"].compression == "gzip"


def test_a_trajectory_without_raw_streams_is_stored_in_full(tmp_path):
    t = make_traj(0)
    t.raw = None
    path = write_dataset(tmp_path / "d.h5", [t])
    assert_same(read_dataset(path)[0], t, raw=False)
    with h5py.File(path, "r") as f:
        g = f["trajectories/000000"]
        assert "tactile_frame" not in g and "audio_end" not in g and "raw" not in g
        assert g["tactile"].chunks[0] == 1 and g["tactile"].compression == "gzip"
        assert g["audio"].chunks == (1, 22050) and g["audio"].compression == "lzf"


def test_arrays_the_raw_streams_do_not_reproduce_are_stored_in_full(tmp_path):
    t = make_traj(0)
    t.tactile = t.tactile.copy()
    t.tactile[3, 0, 0, 0] ^= 1  # no longer a raw frame; the audio still is raw audio
    u = make_traj(1)
    u.audio = u.audio.copy()
    u.audio[2, 5] += 1.0
    path = write_dataset(tmp_path / "d.h5", [t, u])
    back = read_dataset(path)
    assert_same(back[0], t)
    assert_same(back[1], u)
    for a, b in zip(read_dataset(path, load_raw=False), (t, u)):
        assert_same(a, b, raw=False)
    with h5py.File(path, "r") as f:
        g0, g1 = f["trajectories/000000"], f["trajectories/000001"]
        assert "tactile" in g0 and "tactile_frame" not in g0 and "audio_end" in g0 and "audio" not in g0
        assert "tactile_frame" in g1 and "audio" in g1 and "audio_end" not in g1


def test_round_trip_of_the_aligned_arrays_at_other_rates_and_spans(tmp_path):
    # 5 Hz samples of 15 Hz frames reference every third frame (not one contiguous run); a later start
    # references only part of the streams.
    trajs = [make_trajectory(make_raw(seed=3), source="spacemouse", outcome="success",
                             scenario="round_peg", seed=3, calibration=np.eye(4), rate_hz=5.0),
             make_trajectory(make_raw(seed=4), source="human", outcome="success", scenario="round_peg",
                             seed=4, calibration=np.eye(4), start_time=0.5, end_time=1.0)]
    path = write_dataset(tmp_path / "d.h5", trajs)
    with h5py.File(path, "r") as f:
        frames = f["trajectories/000000/tactile_frame"][()]
        assert np.all(np.diff(frames) == 3)
        assert f["trajectories/000001/tactile_frame"][0] > 0
    for load_raw in (True, False):
        for a, b in zip(read_dataset(path, load_raw=load_raw), trajs):
            assert_same(a, b, raw=load_raw)
            assert a.tactile.flags.c_contiguous and a.audio.flags.c_contiguous


def _write_v1(path, trajectories):
    """The version 1 writer as it was: aligned tactile and audio stored in full beside raw/."""
    with h5py.File(path, "w") as f:
        f.attrs["format"] = "mimictouch_drake.dataset"
        f.attrs["schema_version"] = np.int64(1)
        group = f.create_group("trajectories")
        for i, traj in enumerate(trajectories):
            g = group.create_group(f"{i:06d}")
            g.create_dataset("time", data=traj.time)
            g.create_dataset("X_WE", data=traj.X_WE)
            g.create_dataset("tactile", data=traj.tactile, chunks=(1,) + traj.tactile.shape[1:],
                             compression="gzip", compression_opts=4, shuffle=True)
            g.create_dataset("audio", data=traj.audio, chunks=(1, traj.audio.shape[1]),
                             compression="lzf", shuffle=True)
            for name in ("action", "serial", "phase", "calibration"):
                g.create_dataset(name, data=getattr(traj, name))
            for name in ("source", "outcome", "scenario"):
                g.attrs[name] = getattr(traj, name)
            g.attrs["seed"] = np.int64(traj.seed)
            g.attrs["rate_hz"] = np.float64(traj.rate_hz)
            g.attrs["audio_rate_hz"] = np.float64(traj.audio_rate_hz)
            if traj.raw is not None:
                raw, r = g.create_group("raw"), traj.raw
                raw.create_dataset("pose_times", data=np.asarray(r.pose_times, np.float64))
                raw.create_dataset("poses", data=np.asarray(r.poses, np.float64))
                raw.create_dataset("tactile_times", data=np.asarray(r.tactile_times, np.float64))
                raw.create_dataset("tactile_images", data=r.tactile_images,
                                   chunks=(1,) + r.tactile_images.shape[1:],
                                   compression="gzip", compression_opts=4, shuffle=True)
                raw.create_dataset("audio", data=np.asarray(r.audio, np.float32),
                                   chunks=(min(len(r.audio), 1 << 16),), compression="lzf", shuffle=True)
                raw.attrs["audio_rate"] = np.float64(r.audio_rate)
                raw.attrs["audio_start_time"] = np.float64(r.audio_start_time)
    return path


def test_version_1_files_still_read_and_append(tmp_path):
    trajs = [make_traj(0), make_traj(1, source="spacemouse", outcome="failure")]
    path = _write_v1(tmp_path / "v1.h5", trajs)
    for load_raw in (True, False):
        for a, b in zip(read_dataset(path, load_raw=load_raw), trajs):
            assert_same(a, b, raw=load_raw)
    assert dataset_info(path)["samples"] == 2 * len(trajs[0])
    assert dataset_info(path)["audio_window_samples"] == 22050
    append_trajectories(path, [make_traj(2)])
    with h5py.File(path, "r") as f:
        assert f.attrs["schema_version"] == 2
        assert "tactile" in f["trajectories/000000"] and "tactile_frame" in f["trajectories/000002"]
    back = read_dataset(path)
    assert [t.seed for t in back] == [0, 1, 2]
    for a, b in zip(back, trajs + [make_traj(2)]):
        assert_same(a, b)
    assert dataset_info(path)["trajectories"] == 3


def test_version_2_stores_each_frame_and_audio_sample_once(tmp_path):
    # Noisy frames and audio, as the simulator's, do not compress: v1's copies cost their full size.
    trajs = [make_traj(0, shape=(48, 64)), make_traj(1, shape=(48, 64))]
    v1 = _write_v1(tmp_path / "v1.h5", trajs).stat().st_size
    v2 = write_dataset(tmp_path / "v2.h5", trajs).stat().st_size
    assert v2 < 0.45 * v1, (v1, v2)
    for a, b in zip(read_dataset(tmp_path / "v2.h5"), trajs):
        assert_same(a, b)


@pytest.mark.parametrize("tamper, field", [
    (lambda g: g["tactile_frame"].__setitem__(2, len(g["raw/tactile_images"])), "tactile_frame"),
    (lambda g: g["tactile_frame"].__setitem__(0, -1), "tactile_frame"),
    (lambda g: g["audio_end"].__setitem__(3, len(g["raw/audio"]) + 1), "audio_end"),
    (lambda g: g["audio_end"].__setitem__(0, 22049), "audio_end"),  # the window would start before 0
    (lambda g: g.attrs.__setitem__("audio_window_samples", 0), "audio_window_samples"),
    (lambda g: g.attrs.__delitem__("audio_window_samples"), "audio_window_samples"),
    (lambda g: (g.__delitem__("tactile_frame"),
                g.create_dataset("tactile_frame", data=np.zeros(4, np.int64))), "tactile_frame"),
    (lambda g: (g.__delitem__("audio_end"),
                g.create_dataset("audio_end", data=np.zeros(len(g["time"]), float))), "audio_end"),
    (lambda g: g.__delitem__("raw"), "tactile_frame"),
    (lambda g: g.__delitem__("tactile_frame"), "tactile"),
])
@pytest.mark.parametrize("load_raw", [True, False])
def test_bad_indices_name_trajectory_and_field(tmp_path, tamper, field, load_raw):
    path = write_dataset(tmp_path / "d.h5", [make_traj(0), make_traj(1)])
    with h5py.File(path, "r+") as f:
        tamper(f["trajectories/000001"])
    with pytest.raises(DatasetError) as e:
        read_dataset(path, load_raw=load_raw)
    assert "d.h5" in str(e.value) and "trajectory 000001" in str(e.value) and f"{field}:" in str(e.value)


def test_info_counts(tmp_path):
    path = write_dataset(tmp_path / "d.h5", [make_traj(0), make_traj(1, source="spacemouse"),
                                             make_traj(2, outcome="suboptimal")])
    info = dataset_info(path)
    T = len(make_traj(0))
    assert info == {"trajectories": 3, "samples": 3 * T, "rate_hz": 15.0,
                    "audio_window_samples": 22050, "audio_rate_hz": 44100.0,
                    "by_source": {"human": 2, "spacemouse": 1},
                    "by_outcome": {"success": 2, "suboptimal": 1}}


def test_read_successful_keeps_the_successes_with_their_indices(tmp_path):
    path = write_dataset(tmp_path / "d.h5", [make_traj(0, outcome="failure"), make_traj(1),
                                             make_traj(2, outcome="suboptimal"), make_traj(3)])
    indices, good, total = read_successful(path)
    assert indices == [1, 3] and total == 4
    assert [t.seed for t in good] == [make_traj(1).seed, make_traj(3).seed]
    assert all(t.outcome == "success" and t.raw is None for t in good)
    failed = write_dataset(tmp_path / "f.h5", [make_traj(0, outcome="failure")])
    with pytest.raises(ValueError, match="f.h5: none of its 1 trajectories"):
        read_successful(failed)


def test_append_keeps_the_old_ones(tmp_path):
    path = tmp_path / "d.h5"
    append_trajectories(path, [make_traj(0)])  # creates
    append_trajectories(path, [make_traj(1), make_traj(2)])
    back = read_dataset(path)
    assert [t.seed for t in back] == [0, 1, 2]
    assert_same(back[0], make_traj(0))


def test_append_failing_midway_leaves_the_old_file(tmp_path, monkeypatch):
    path = write_dataset(tmp_path / "d.h5", [make_traj(0)])
    before = path.read_bytes()
    calls = []
    original = dataset_writing._write_trajectory

    def flaky(group, traj):
        calls.append(1)
        if len(calls) == 2:
            raise RuntimeError("disk full")
        original(group, traj)

    monkeypatch.setattr(dataset_writing, "_write_trajectory", flaky)
    with pytest.raises(RuntimeError, match="disk full"):
        append_trajectories(path, [make_traj(1), make_traj(2)])
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["d.h5"]  # no temporary left behind
    bad = make_traj(3)
    bad.source = "wizard"
    monkeypatch.setattr(dataset_writing, "_write_trajectory", original)
    with pytest.raises(DatasetError, match="trajectory 1: source"):
        append_trajectories(path, [make_traj(1), bad])
    assert path.read_bytes() == before


def test_truncated_file_is_named(tmp_path):
    path = write_dataset(tmp_path / "d.h5", [make_traj(0)])
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match="d.h5"):
        read_dataset(path)


@pytest.mark.parametrize("tamper, field", [
    (lambda g: g.__delitem__("action"), "action"),
    (lambda g: (g.__delitem__("phase"), g.create_dataset("phase", data=np.zeros(3, np.int8))), "phase"),
    (lambda g: g["X_WE"].__setitem__((2, 0, 3), 5.0), "action"),  # the action no longer reaches it
    (lambda g: g["serial"].__setitem__(1, 7), "serial"),
    (lambda g: g.attrs.__setitem__("outcome", "great"), "outcome"),
    (lambda g: (g.__delitem__("time"), g.create_dataset("time", data=np.arange(1, dtype=float))),
     "time"),
])
def test_tampered_trajectory_names_trajectory_and_field(tmp_path, tamper, field):
    path = write_dataset(tmp_path / "d.h5", [make_traj(0), make_traj(1)])
    with h5py.File(path, "r+") as f:
        tamper(f["trajectories/000001"])
    with pytest.raises(DatasetError) as e:
        read_dataset(path)
    assert "d.h5" in str(e.value) and "trajectory 000001" in str(e.value) and f"{field}:" in str(e.value)


def test_wrong_format_or_version(tmp_path):
    path = write_dataset(tmp_path / "d.h5", [make_traj(0)])
    with h5py.File(path, "r+") as f:
        f.attrs["schema_version"] = 3
    with pytest.raises(DatasetError, match="schema_version: expected 1 or 2, got 3"):
        read_dataset(path)
    with h5py.File(path, "r+") as f:
        f.attrs["format"] = "something.else"
    with pytest.raises(DatasetError, match="format"):
        dataset_info(path)


def test_validate_names_the_field():
    t = make_traj(0)
    t.phase = t.phase.copy()
    t.phase[3] = 9
    with pytest.raises(DatasetError, match="here: phase: .*9"):
        t.validate("here")
    t = make_traj(0)
    t.audio = t.audio.astype(np.float64)
    with pytest.raises(DatasetError, match="audio: expected dtype float32"):
        t.validate()
    t = make_traj(0)
    t.action = t.action.copy()
    t.action[-1, 0] = 1e-3
    with pytest.raises(DatasetError, match="last sample's action"):
        t.validate()


def _flip_bytes_inside(path, dataset: str, n: int = 4096, seed: int = 0):
    """Overwrites `n` bytes with random ones inside the stored data of `dataset` (as a bad disk
    sector or a copy gone wrong would), not in the file's metadata."""
    with h5py.File(path, "r") as f:
        d = f[dataset]
        info = d.id.get_chunk_info(d.id.get_num_chunks() // 2)
        offset, size = info.byte_offset, info.size
    n = min(n, size)
    data = bytearray(path.read_bytes())
    start = offset + (size - n) // 2
    data[start:start + n] = np.random.default_rng(seed).integers(0, 256, n, np.uint8).tobytes()
    path.write_bytes(bytes(data))


def test_flipped_bytes_are_caught_by_the_checksums_naming_trajectory_and_field(tmp_path, capsys):
    from mimictouch_drake.cli import main
    from mimictouch_drake.data.dataset import verify_dataset

    path = write_dataset(tmp_path / "d.h5", [make_traj(0), make_traj(1, duration=3.0)])
    check = verify_dataset(path)
    assert check["ok"] and not check["unprotected"] and check["trajectories"] == 2
    assert main(["dataset", "info", str(path), "--verify"]) == 0
    assert "every checksum matches" in capsys.readouterr().out

    _flip_bytes_inside(path, "trajectories/000001/raw/audio")
    assert dataset_info(path)["trajectories"] == 2  # metadata alone still reads
    check = verify_dataset(path)
    assert not check["ok"] and len(check["corrupt"]) == 1
    assert check["corrupt"][0].startswith("trajectory 000001: raw/audio:")
    assert main(["dataset", "info", str(path), "--verify"]) == 1
    out = capsys.readouterr().out
    assert "corrupt: trajectory 000001: raw/audio" in out and "do not use this file" in out
    for load_raw in (True, False):  # the aligned windows are read from the raw audio too
        with pytest.raises(DatasetError, match="trajectory 000001: raw(/|: )audio: unreadable"):
            read_dataset(path, load_raw=load_raw)


def test_a_killed_writer_leaves_the_old_file_and_the_next_write_removes_its_temporary(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    path = write_dataset(tmp_path / "d.h5", [make_traj(0)])
    before = path.read_bytes()
    # A writer appending a large trajectory, killed with SIGKILL while it writes.
    script = ("import numpy as np, sys\n"
              "sys.path.insert(0, sys.argv[2])\n"
              "from test_dataset import make_traj\n"
              "from mimictouch_drake.data.dataset import append_trajectories\n"
              "while True:\n"
              "    append_trajectories(sys.argv[1], [make_traj(1, duration=20.0, shape=(60, 80))])\n")
    writer = subprocess.Popen([sys.executable, "-c", script, str(path),
                               os.path.dirname(__file__)])
    deadline = time.monotonic() + 60
    while not list(tmp_path.glob(".d.h5.*.tmp")) and time.monotonic() < deadline:
        time.sleep(0.01)
    writer.send_signal(signal.SIGKILL)
    writer.wait()
    left = list(tmp_path.glob(".d.h5.*.tmp"))
    assert left, "the writer never started writing"
    assert f".d.h5.{writer.pid}." in left[0].name
    # The file is the old one, or the old one plus whole appends that finished before the kill.
    kept = read_dataset(path)
    assert kept[0].seed == 0 and all(t.seed == 1 for t in kept[1:])
    assert len(kept) > 1 or path.read_bytes() == before
    append_trajectories(path, [make_traj(2)])
    assert not list(tmp_path.glob(".d.h5.*.tmp"))  # the dead writer's temporary is gone
    assert read_dataset(path)[-1].seed == 2
