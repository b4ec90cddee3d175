"""ContactMicrophone: the piezo contact microphone at the base of the hole, from contact results.

The paper records a HOYUJI TD-11 piezo contact microphone at 44.1 kHz, placed at the base of the
insertion hole, and feeds the policy the latest 0.5 s (22,050 samples) every policy step (appendix
"Sensor Data Alignment"). Here the sound is synthesized from the plant's contacts with the fixture:
impacts ring the fixture's damped modes, sliding makes band-limited friction noise, and a Gaussian
noise floor lies under both (see `mimictouch_drake.audio_synthesis`).
"""

from __future__ import annotations

import math

from pydrake.systems.framework import Diagram, DiagramBuilder

from mimictouch_drake.systems.contact_sound_synthesizer import ContactSoundSynthesizer
from mimictouch_drake.systems.fixture_contact_sampler import FixtureContactSampler


class ContactMicrophone(Diagram):
    """The contact microphone: a FixtureContactSampler feeding a ContactSoundSynthesizer.

    - Every `contact_sample_period` (default 2 ms) the contacts that involve a fixture body are
      summed into a normal force and a friction drive (force times slip speed), attenuated with
      the distance to the microphone `p_WM`, and kept with their time (FixtureContactSampler).
    - Every `1 / update_rate` (default 1/15 s) the next chunk of `sample_rate / update_rate`
      samples (2,940) is synthesized from the samples of the last period: impacts ring the
      fixture modes, the friction drive sets the level of band-limited friction noise, a noise
      floor lies under both (ContactSoundSynthesizer).

    Outputs: `audio_window` is the latest `window_duration` of audio (22,050 samples), the previous
    window shifted by one chunk with the new chunk at its end; `audio_chunk` is the newest chunk,
    for recording the full stream (publish it every 1/update_rate). Samples in full scale.

    .. pydrake_system::

        name: ContactMicrophone
        input_ports:
        - contact_results
        - body_poses
        - body_spatial_velocities
        output_ports:
        - audio_window
        - audio_chunk

    Connect the inputs to the plant's `get_contact_results_output_port()`,
    `get_body_poses_output_port()` and `get_body_spatial_velocities_output_port()`.

    Recording the stream: a logger that publishes `audio_chunk` every 1/update_rate records every
    chunk exactly once, one period late, because Drake publishes at t_k before it applies the
    discrete updates of t_k: the record at t_k is the chunk computed at t_(k-1), and the record at
    t = 0 is the end of the pre-roll.

    Under the "sap" and "similar" discrete contact approximations a sliding contact glides
    (Drake's DiscreteContactApproximation notes): a peg slid across the block hops, in contact
    every other step, and is heard as a rattle of impacts; "lagged" slides smoothly and is heard
    as scraping.
    """

    def __init__(self, *, plant, fixture_bodies, p_WM, sample_rate: float = 44100.0,
                 window_duration: float = 0.5, update_rate: float = 15.0,
                 contact_sample_period: float = 0.002, seed: int = 0,
                 mode_frequencies=(1200.0, 2700.0, 4900.0, 7300.0),
                 mode_decay_times=(0.040, 0.030, 0.020, 0.012),
                 mode_amplitudes=(1.0, 0.6, 0.4, 0.25),
                 impact_gain: float = 0.005, impact_threshold: float = 0.05,
                 friction_gain: float = 0.05, friction_band=(1000.0, 8000.0),
                 noise_floor: float = 1e-4, attenuation_length: float = 0.1):
        """
        Args:
          plant: the finalized MultibodyPlant whose contact results are connected.
          fixture_bodies: BodyIndex (or RigidBody) list; contacts involving any of them are heard.
          p_WM: microphone position in world, m (3).
          sample_rate: audio sample rate, Hz.
          window_duration: length of `audio_window`, s (a whole number of samples, >= one chunk).
          update_rate: rate of new chunks, Hz (sample_rate / update_rate a whole number).
          contact_sample_period: period of contact sampling, s (<= 1 / update_rate).
          seed: noise seed (>= 0).
          mode_frequencies: fixture mode frequencies, Hz (each below sample_rate / 2).
          mode_decay_times: 1/e decay time of each mode's ringing, s.
          mode_amplitudes: peak ring amplitude of each mode per unit impulse.
          impact_gain: impulse height per N of normal-force rise (full scale / N).
          impact_threshold: normal-force rises between samples below this are not impacts, N.
          friction_gain: friction-noise RMS per N m/s of friction drive (full scale s / (N m)).
          friction_band: pass band of the friction noise, Hz (low, high).
          noise_floor: RMS of the Gaussian noise floor, full scale.
          attenuation_length: distance over which the sound falls to half, m.
        """
        super().__init__()
        if not (math.isfinite(update_rate) and update_rate > 0):
            raise ValueError(f"ContactMicrophone: update_rate must be finite and > 0, got "
                             f"{update_rate}")
        if not (math.isfinite(contact_sample_period) and contact_sample_period > 0):
            raise ValueError(f"ContactMicrophone: contact_sample_period must be finite and > 0, "
                             f"got {contact_sample_period}")
        period = 1.0 / update_rate
        if contact_sample_period > period * (1 + 1e-9):
            raise ValueError(f"ContactMicrophone: contact_sample_period ({contact_sample_period} "
                             f"s) must be <= 1 / update_rate ({period} s)")
        # A period's samples, plus the one at the chunk time and a spare.
        capacity = math.ceil(period / contact_sample_period - 1e-9) + 2
        builder = DiagramBuilder()
        sampler = builder.AddNamedSystem("fixture_contact_sampler", FixtureContactSampler(
            plant=plant, fixture_bodies=fixture_bodies, p_WM=p_WM, period=contact_sample_period,
            capacity=capacity, attenuation_length=attenuation_length))
        self.synthesizer = builder.AddNamedSystem("sound_synthesizer", ContactSoundSynthesizer(
            sample_capacity=capacity, sample_rate=sample_rate, window_duration=window_duration,
            update_rate=update_rate, seed=seed, mode_frequencies=mode_frequencies,
            mode_decay_times=mode_decay_times, mode_amplitudes=mode_amplitudes,
            impact_gain=impact_gain, impact_threshold=impact_threshold,
            friction_gain=friction_gain, friction_band=friction_band, noise_floor=noise_floor))
        builder.Connect(sampler.GetOutputPort("contact_samples"),
                        self.synthesizer.GetInputPort("contact_samples"))
        for name in ("contact_results", "body_poses", "body_spatial_velocities"):
            builder.ExportInput(sampler.GetInputPort(name), name)
        for name in ("audio_window", "audio_chunk"):
            builder.ExportOutput(self.synthesizer.GetOutputPort(name), name)
        builder.BuildInto(self)

    @property
    def chunk_size(self) -> int:
        """New samples per update (sample_rate / update_rate)."""
        return self.synthesizer.chunk_size

    @property
    def window_size(self) -> int:
        """Samples in `audio_window` (window_duration * sample_rate)."""
        return self.synthesizer.window_size
