"""Tests for the ContactMicrophone and its DSP (sensors/microphone/synthesis.py)."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import PdControllerGains, PrismaticJoint, SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from mimictouch_drake import MODELS_DIR
from mimictouch_drake.sensors.microphone.config import ContactMicrophoneConfig
from mimictouch_drake.sensors.microphone.fixture_contact_sampler import UnpackContactSamples
from mimictouch_drake.sensors.microphone.microphone import ContactMicrophone
from mimictouch_drake.sensors.microphone.synthesis import (friction_filter, friction_noise,
                                                           resonator_coefficients, ring_modes)

FS = 44100
CHUNK = 2940  # 44.1 kHz / 15 Hz
WINDOW = 22050  # 0.5 s
FLOOR = 1e-4
PEG_HALF_LENGTH = 0.04
X_WF = RigidTransform([0.0, -0.032, 0.0])  # hole frame: rim centre; the block top is z = 0
P_WM = [0.0, -0.032, -0.04]  # microphone at the base of the hole


def _rms(x) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def _band_energy(x, low: float) -> float:
    spectrum = np.abs(np.fft.rfft(x)) ** 2
    return float(spectrum[np.fft.rfftfreq(len(x), 1 / FS) >= low].sum())


class Rig:
    """A hole block welded at X_WF, a free peg (or one on an x-z slider) and a microphone."""

    def __init__(self, *, peg_position=None, slide_speed=None, table=False, gravity=True,
                 contact_model="hydroelastic_with_fallback", approximation="sap", seed=0):
        builder = DiagramBuilder()
        plant, _ = AddMultibodyPlant(MultibodyPlantConfig(
            time_step=2e-3, contact_model=contact_model,
            discrete_contact_approximation=approximation),
            builder)
        parser = Parser(plant)
        (fixture,) = parser.AddModels(str(MODELS_DIR / "fixtures" / "hole.sdf"))
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("fixture", fixture), X_WF)
        if table:
            (t,) = parser.AddModels(str(MODELS_DIR / "table.sdf"))
            plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("table", t),
                             RigidTransform([0.0, 0.0, -0.075]))  # its top at z = -0.05
        (peg,) = parser.AddModels(str(MODELS_DIR / "pegs" / "peg.sdf"))
        peg_body = plant.GetBodyByName("peg", peg)
        if slide_speed is not None:
            # The peg upright on a slider: x driven at slide_speed (damping-only PD), z free.
            carriage = plant.AddRigidBody("carriage", peg,
                                          SpatialInertia.SolidBoxWithMass(0.1, 0.02, 0.02, 0.02))
            x = plant.AddJoint(PrismaticJoint("x", plant.world_frame(), carriage.body_frame(),
                                              [1.0, 0.0, 0.0]))
            z = plant.AddJoint(PrismaticJoint("z", carriage.body_frame(), peg_body.body_frame(),
                                              [0.0, 0.0, 1.0]))
            drive = plant.AddJointActuator("x_drive", x)
            drive.set_controller_gains(PdControllerGains(p=0.0, d=50.0))
            x.set_default_translation(-0.02)
            z.set_default_translation(PEG_HALF_LENGTH - 1e-4)
        if not gravity:
            plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, 0.0])
        plant.Finalize()
        if slide_speed is None:
            plant.SetDefaultFloatingBaseBodyPose(peg_body, RigidTransform(peg_position))
        else:
            source = builder.AddSystem(ConstantVectorSource([0.0, slide_speed]))
            builder.Connect(source.get_output_port(), plant.get_desired_state_input_port(peg))
        self.mic = builder.AddSystem(ContactMicrophone(
            plant=plant, fixture_bodies=[plant.GetBodyByName("fixture", fixture).index()],
            p_WM=P_WM, config=ContactMicrophoneConfig(noise_floor=FLOOR, seed=seed)))
        builder.Connect(plant.get_contact_results_output_port(),
                        self.mic.GetInputPort("contact_results"))
        builder.Connect(plant.get_body_poses_output_port(), self.mic.GetInputPort("body_poses"))
        builder.Connect(plant.get_body_spatial_velocities_output_port(),
                        self.mic.GetInputPort("body_spatial_velocities"))
        self.log = LogVectorOutput(self.mic.GetOutputPort("audio_chunk"), builder,
                                   publish_period=1 / 15)
        self.plant = plant
        self.diagram = builder.Build()
        self.simulator = Simulator(self.diagram)
        self.context = self.simulator.get_mutable_context()

    def advance(self, t: float) -> None:
        self.simulator.AdvanceTo(t)

    def window(self) -> np.ndarray:
        return self.mic.GetOutputPort("audio_window").Eval(
            self.mic.GetMyContextFromRoot(self.context)).copy()

    def stream(self) -> np.ndarray:
        """The chunks logged so far, concatenated.

        A publish at t_k sees the state before the discrete updates at t_k: the record at t = 0
        is the end of the pre-roll, the one at t_k the chunk computed at t_(k-1).
        """
        return self.log.FindLog(self.context).data().T.ravel()

    def num_contacts(self) -> int:
        results = self.plant.get_contact_results_output_port().Eval(
            self.plant.GetMyContextFromRoot(self.context))
        return results.num_hydroelastic_contacts() + results.num_point_pair_contacts()


ABOVE_RIM = [0.02, -0.032, PEG_HALF_LENGTH + 0.015]  # off centre, straddling the rim, 15 mm up


@pytest.fixture(scope="module")
def drop():
    """The peg dropped 15 mm onto the rim, simulated for 1 s (window after 0.4 s kept)."""
    rig = Rig(peg_position=ABOVE_RIM)
    rig.advance(0.4 + 1e-3)
    rig.window_at_04 = rig.window()
    rig.advance(1.0 + 1e-3)
    return rig


def test_ports_and_sizes(drop):
    mic = drop.mic
    assert [mic.get_input_port(i).get_name() for i in range(mic.num_input_ports())] == [
        "contact_results", "body_poses", "body_spatial_velocities"]
    assert mic.chunk_size == CHUNK and mic.window_size == WINDOW
    assert drop.window().shape == (WINDOW,)
    chunk = mic.GetOutputPort("audio_chunk").Eval(mic.GetMyContextFromRoot(drop.context))
    assert chunk.shape == (CHUNK,)
    np.testing.assert_array_equal(drop.window()[-CHUNK:], chunk)


def test_no_fixture_contact_is_noise_floor():
    # The peg falls 0.25 m away from the block onto the table: a contact, but not the fixture's.
    rig = Rig(peg_position=[0.25, 0.0, -0.05 + PEG_HALF_LENGTH + 0.01], table=True)
    windows = [rig.window()]  # the first window, before any update
    rig.advance(0.6 + 1e-3)
    assert rig.num_contacts() > 0
    windows.append(rig.window())
    for w in windows:
        assert _rms(w) == pytest.approx(FLOOR, rel=0.2)


def test_peg_held_in_air_is_noise_floor():
    rig = Rig(peg_position=[0.0, 0.0, 0.3], gravity=False)
    rig.advance(0.6 + 1e-3)
    assert rig.num_contacts() == 0
    assert _rms(rig.window()) == pytest.approx(FLOOR, rel=0.2)


@pytest.mark.parametrize("contact_model", ["hydroelastic_with_fallback", "point"])
def test_drop_on_rim_is_loud(drop, contact_model):
    if contact_model == "point":
        rig = Rig(peg_position=ABOVE_RIM, contact_model=contact_model)
        rig.advance(0.4 + 1e-3)
        window = rig.window()
    else:
        window = drop.window_at_04
    assert 20 * np.log10(_rms(window) / FLOOR) > 20.0


@pytest.fixture(scope="module")
def slides():
    """The upright peg on the block top, slid at 0.05 m/s (4 cm in 0.8 s) and at rest, 0.8 s.

    "lagged": SAP's convex approximation makes a sliding contact glide, so that the peg hops
    (contact in half of the steps) and the sound is a rattle of impacts, not scraping.
    """
    rigs = {}
    for speed in (0.05, 0.0):
        rig = Rig(slide_speed=speed, approximation="lagged")
        rig.advance(0.8 + 1e-3)
        assert rig.num_contacts() > 0  # the peg stayed on the block
        rigs[speed] = rig
    return rigs


def test_scraping_has_more_high_frequency_energy_than_resting(slides):
    # Audio of 0.3-0.8 s: the settling click has died out.
    windows = {speed: rig.window() for speed, rig in slides.items()}
    scrape, rest = _band_energy(windows[0.05], 2000), _band_energy(windows[0.0], 2000)
    assert scrape > 30 * rest  # > 15 dB (about 22 dB seen)
    assert _rms(windows[0.0]) == pytest.approx(FLOOR, rel=0.2)


def test_sampler_levels_are_the_attenuated_weight_and_the_slip(slides):
    period = ContactMicrophoneConfig().contact_sample_period  # the default, 10 ms
    for speed, rig in slides.items():
        sampler = rig.mic.GetSubsystemByName("fixture_contact_sampler")
        count, times, forces, drives = UnpackContactSamples(
            sampler.GetOutputPort("contact_samples").Eval(
                sampler.GetMyContextFromRoot(rig.context)))
        assert count == round(0.8 / period) + 1  # samples at 0, 10 ms, ..., 0.8 s
        order = np.argsort(times)
        np.testing.assert_allclose(np.diff(times[order]), period, rtol=1e-9)
        assert times[order[-1]] == pytest.approx(0.8)
        # The peg's weight presses on the block; the level is it, attenuated over the distance
        # from the contact to the microphone.
        plant_context = rig.plant.GetMyContextFromRoot(rig.context)
        results = rig.plant.get_contact_results_output_port().Eval(plant_context)
        (info,) = [results.hydroelastic_contact_info(i)
                   for i in range(results.num_hydroelastic_contacts())]
        d = np.linalg.norm(info.contact_surface().centroid() - P_WM)
        weight = rig.plant.GetBodyByName("peg").default_mass() * 9.81
        force, drive = forces[order[-1]], drives[order[-1]]
        assert force == pytest.approx(weight / (1 + d / 0.1), rel=0.01)
        # The friction drive is that level times the slip speed: the peg's speed on the block.
        v_peg = rig.plant.GetBodyByName("peg").EvalSpatialVelocityInWorld(
            plant_context).translational()
        assert drive / force == pytest.approx(np.linalg.norm(v_peg), rel=0.02, abs=1e-6)
        assert (drive / force > 0.04) == (speed > 0)  # about 0.044 m/s at 0.05 (damping drive)


def test_windows_overlap_exactly_and_stream_is_continuous(drop):
    rig = Rig(peg_position=ABOVE_RIM)
    rig.advance(1e-3)  # the chunk of t = 0
    previous = rig.window()
    for k in range(1, 10):
        rig.advance(k / 15 + 1e-3)
        window = rig.window()
        np.testing.assert_array_equal(window[:-CHUNK], previous[CHUNK:])
        previous = window

    # Logged at t = 0, 1/15, ..., 1: the pre-roll's end, then the chunks of t = 0 ... 14/15.
    logged = drop.stream()
    assert len(logged) == 16 * CHUNK
    window = drop.window()  # at t = 1 + 1 ms: its last chunk is the one computed at t = 1
    stream = np.concatenate((logged, window[-CHUNK:]))
    np.testing.assert_array_equal(stream[-WINDOW:], window)
    assert _rms(stream) > 10 * FLOOR  # the impact is in it
    diffs = np.abs(np.diff(stream))
    loud = 0
    for border in range(CHUNK, len(stream), CHUNK):
        jump = abs(stream[border] - stream[border - 1])
        around = np.r_[diffs[border - 200:border - 1], diffs[border:border + 199]]
        assert jump <= around.max()
        before, after = _rms(stream[border - 100:border]), _rms(stream[border:border + 100])
        if before > 10 * FLOOR:  # ringing through the border does not stop at it
            loud += 1
            assert after > 0.5 * before
    assert loud >= 2


def test_chunked_filtering_equals_one_pass():
    rng = np.random.default_rng(3)
    x = np.zeros(3 * CHUNK)
    x[rng.integers(0, len(x), 12)] = rng.uniform(0.1, 1.0, 12)
    coefficients = [resonator_coefficients(f, d, 1.0, FS)
                    for f, d in [(1200, 0.04), (2700, 0.03), (7300, 0.012)]]
    b = np.array([c[0] for c in coefficients])
    a = np.array([c[1] for c in coefficients])
    white = rng.standard_normal(len(x))
    envelope = np.linspace(0.0, 2.0, len(x))
    sos, gain = friction_filter((1000, 8000), FS)
    whole_modes, _ = ring_modes(x, b, a, np.zeros((3, 2)))
    whole_noise, _ = friction_noise(white, envelope, sos, gain, np.zeros((sos.shape[0], 2)))
    mode_zi, sos_zi = np.zeros((3, 2)), np.zeros((sos.shape[0], 2))
    parts_modes, parts_noise = [], []
    for s in (slice(0, 1000), slice(1000, 1000), slice(1000, 5000), slice(5000, None)):
        y, mode_zi = ring_modes(x[s], b, a, mode_zi)
        parts_modes.append(y)
        y, sos_zi = friction_noise(white[s], envelope[s], sos, gain, sos_zi)
        parts_noise.append(y)
    np.testing.assert_allclose(np.concatenate(parts_modes), whole_modes, atol=1e-12)
    np.testing.assert_allclose(np.concatenate(parts_noise), whole_noise, atol=1e-12)
    # A unit impulse rings at the mode's amplitude and frequency and decays at its rate.
    impulse = np.zeros(FS // 10)
    impulse[0] = 1.0
    ring, _ = ring_modes(impulse, b[:1], a[:1], np.zeros((1, 2)))
    assert np.abs(ring[:100]).max() == pytest.approx(1.0, abs=0.02)
    assert np.abs(ring[1764:1864]).max() == pytest.approx(np.exp(-1.0), rel=0.03)  # at 40 ms
    assert np.argmax(np.abs(np.fft.rfft(ring))) * 10 == pytest.approx(1200, abs=10)
    # Unit-RMS band noise: about 1 where the envelope is 1.
    noise, _ = friction_noise(rng.standard_normal(FS), np.ones(FS), sos, gain,
                              np.zeros((sos.shape[0], 2)))
    assert _rms(noise) == pytest.approx(1.0, rel=0.05)
    assert _band_energy(noise, 1000) > 0.9 * _band_energy(noise, 0)


def test_ring_modes_is_the_sum_of_scipy_lfilter_per_mode():
    from scipy import signal
    rng = np.random.default_rng(4)
    x = np.where(rng.uniform(size=CHUNK) < 0.002, rng.uniform(0.1, 1.0, CHUNK), 0.0)
    coefficients = [resonator_coefficients(f, d, 0.7, FS) for f, d in [(900, 0.05), (4100, 0.02)]]
    b = np.array([c[0] for c in coefficients])
    a = np.array([c[1] for c in coefficients])
    zi = rng.normal(0, 0.1, (2, 2))
    expected = [signal.lfilter(b[k], a[k], x, zi=zi[k]) for k in range(2)]
    y, zf = ring_modes(x, b, a, zi)
    np.testing.assert_allclose(y, expected[0][0] + expected[1][0], atol=1e-12)
    np.testing.assert_allclose(zf, [expected[0][1], expected[1][1]], atol=1e-12)


def test_same_seed_same_samples_other_seed_other_noise():
    windows = []
    for seed in (0, 0, 1):
        rig = Rig(peg_position=ABOVE_RIM, seed=seed)
        rig.advance(0.3 + 1e-3)
        windows.append(rig.window())
    np.testing.assert_array_equal(windows[0], windows[1])
    assert not np.allclose(windows[0], windows[2])
    # A context reset gives the first window again.
    rig = Rig(peg_position=ABOVE_RIM, seed=0)
    first = rig.window()
    rig.advance(0.2)
    rig.diagram.SetDefaultContext(rig.context)
    np.testing.assert_array_equal(rig.window(), first)


@pytest.fixture(scope="module")
def plant():
    rig = Rig(peg_position=ABOVE_RIM)
    return rig.plant


@pytest.mark.parametrize("kwargs, name", [
    (dict(sample_rate=0.0), "sample_rate"),
    (dict(sample_rate=-44100.0), "sample_rate"),
    (dict(update_rate=0.0), "update_rate"),
    (dict(contact_sample_period=-0.002), "contact_sample_period"),
    (dict(contact_sample_period=0.1), "contact_sample_period"),
    (dict(update_rate=13.0), "update_rate"),  # 44100 / 13 is not a whole number
    (dict(window_duration=0.05), "window_duration"),  # shorter than a chunk
    (dict(window_duration=0.50001), "window_duration"),  # not a whole number of samples
    (dict(seed=-1), "seed"),
    (dict(p_WM=[0.0, 0.0]), "p_WM"),
    (dict(mode_frequencies=[1200.0, 30000.0]), "mode_frequencies"),
    (dict(mode_decay_times=[0.04, 0.0, 0.02, 0.01]), "mode_decay_times"),
    (dict(noise_floor=-1e-4), "noise_floor"),
    (dict(friction_band=[8000.0, 1000.0]), "friction_band"),
    (dict(fixture_bodies=[]), "fixture_bodies"),
])
def test_bad_configuration_names_the_parameter(plant, kwargs, name):
    args = dict(plant=plant, fixture_bodies=[plant.GetBodyByName("fixture").index()], p_WM=P_WM)
    settings = {k: v for k, v in kwargs.items() if k not in args}
    args.update({k: v for k, v in kwargs.items() if k in args})
    with pytest.raises(ValueError, match=name):
        ContactMicrophone(**args, config=ContactMicrophoneConfig(**settings))
