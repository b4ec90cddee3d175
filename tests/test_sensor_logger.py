"""The SensorLogger and the raw-stream files it produces."""

import numpy as np
import pytest

from mimictouch_drake.data.raw_streams import LoadRawStreams, RawStreams, RawStreamsError
from mimictouch_drake.data.sensor_files import SaveSensorFiles
from mimictouch_drake.scenario import LoadScenario
from mimictouch_drake.simulation import InsertionEpisode


@pytest.fixture(scope="module")
def recorded(scenario_file):
    """One second of the Shift scenario (the peg strikes the rim at about 1.2 s: run 1.6 s)."""
    scenario = LoadScenario(filename=scenario_file, scenario_name="Shift")
    episode = InsertionEpisode(scenario, log_sensors=True)
    episode.run(duration=1.6)
    return episode, episode.streams()


def test_streams_have_their_native_rates_and_timestamps(recorded):
    episode, streams = recorded
    assert np.allclose(np.diff(streams.pose_times), 1 / 60)
    assert np.allclose(np.diff(streams.tactile_times), 1 / 15)
    assert streams.tactile_times[0] == pytest.approx(0.0)
    assert streams.tactile_images.shape[1:] == (240, 320, 3)
    assert streams.audio_rate == 44100
    # The audio stream is continuous: one 2,940-sample chunk per 1/15 s, ending at the last
    # chunk's time, which is no later than the simulation.
    n_chunks = len(streams.audio) / 2940
    assert n_chunks == int(n_chunks)
    end = streams.audio_start_time + len(streams.audio) / 44100
    assert end <= episode.context.get_time() + 1e-9
    assert end > episode.context.get_time() - 2 / 15


def test_logged_pose_matches_the_plant(recorded):
    episode, streams = recorded
    X_WE_now = episode.diagram.GetSubsystemByName("station").GetOutputPort("ee.X_WE").Eval(
        episode.diagram.GetSubsystemByName("station").GetMyContextFromRoot(episode.context))
    # The last logged pose is at most 1/60 s old; the arm moves at most ~0.15 m/s.
    assert np.linalg.norm(streams.poses[-1][:3, 3] - X_WE_now.translation()) < 0.15 / 60 + 1e-3


def test_logged_frames_are_what_the_sensor_saw(recorded):
    """The last logged frame (captured at t_k) is the sensor's current frame once no new frame
    has been captured since: run to just before the next capture and compare."""
    episode, streams = recorded
    station = episode.diagram.GetSubsystemByName("station")
    t_last = streams.tactile_times[-1]
    assert t_last <= episode.context.get_time() + 1e-9
    image = station.GetOutputPort("tactile.image").Eval(
        station.GetMyContextFromRoot(episode.context)).data
    if episode.context.get_time() - t_last < 1 / 15 - 1e-9:
        np.testing.assert_array_equal(streams.tactile_images[-1], image)
    # Touch shows: frames once the peg presses the rim differ from the first grasp frames.
    assert np.abs(streams.tactile_images[-1].astype(int) - streams.tactile_images[3]).max() > 20


def test_audio_is_loud_after_the_strike(recorded):
    _, streams = recorded
    t = streams.audio_start_time + np.arange(len(streams.audio)) / streams.audio_rate
    quiet = streams.audio[t < 0.8]
    loud = streams.audio[t > 1.2]
    assert 20 * np.log10(np.sqrt(np.mean(loud**2)) / np.sqrt(np.mean(quiet**2))) > 20


def test_round_trip_and_sensor_files(recorded, tmp_path):
    _, streams = recorded
    written = SaveSensorFiles(streams, tmp_path)
    names = {p.relative_to(tmp_path).as_posix() for p in written}
    assert {"tactile_contact_sheet.png", "microphone.wav", "microphone_spectrogram.png",
            "streams.npz", "tactile/frame_0000.png"} <= names
    assert len([n for n in names if n.startswith("tactile/")]) == len(streams.tactile_times)
    loaded = LoadRawStreams(tmp_path / "streams.npz")
    np.testing.assert_array_equal(loaded.tactile_images, streams.tactile_images)
    np.testing.assert_array_equal(loaded.audio, streams.audio)
    np.testing.assert_allclose(loaded.poses, streams.poses)
    import scipy.io.wavfile
    rate, audio = scipy.io.wavfile.read(tmp_path / "microphone.wav")
    assert rate == 44100 and np.array_equal(audio, streams.audio)


def test_bad_raw_stream_files_are_named(tmp_path, recorded):
    _, streams = recorded
    path = streams.save(tmp_path / "s.npz")
    data = path.read_bytes()
    (tmp_path / "truncated.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(RawStreamsError, match="truncated.npz"):
        LoadRawStreams(tmp_path / "truncated.npz")
    bad = RawStreams(**{**streams.__dict__, "poses": streams.poses[:-1]})
    with pytest.raises(RawStreamsError, match="poses"):
        bad.save(tmp_path / "bad.npz")
    assert not (tmp_path / "bad.npz").exists()
    np.savez(tmp_path / "old.npz", schema_version=99)
    with pytest.raises(RawStreamsError, match="schema_version"):
        LoadRawStreams(tmp_path / "old.npz")
    # A failed save leaves the earlier file intact.
    with pytest.raises(RawStreamsError):
        bad.save(path)
    assert LoadRawStreams(path).tactile_images.shape == streams.tactile_images.shape
