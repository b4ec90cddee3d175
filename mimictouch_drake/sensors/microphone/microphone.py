"""ContactMicrophone: the piezo contact microphone at the base of the hole, from contact results.

The paper records a HOYUJI TD-11 piezo contact microphone at 44.1 kHz, placed at the base of the
insertion hole, and feeds the policy the latest 0.5 s (22,050 samples) every policy step (appendix
"Sensor Data Alignment"). Here the sound is synthesized from the plant's contacts with the fixture:
impacts ring the fixture's damped modes, sliding makes band-limited friction noise, and a Gaussian
noise floor lies under both (see `synthesis.py` beside this file).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

from pydrake.systems.framework import Diagram, DiagramBuilder

from mimictouch_drake.sensors.microphone.config import ContactMicrophoneConfig
from mimictouch_drake.sensors.microphone.fixture_contact_sampler import FixtureContactSampler
from mimictouch_drake.sensors.microphone.sound_synthesizer import ContactSoundSynthesizer

if TYPE_CHECKING:
    import numpy as np
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import BodyIndex, RigidBody


class ContactMicrophone(Diagram):
    """The contact microphone: a FixtureContactSampler feeding a ContactSoundSynthesizer.

    - Every `config.contact_sample_period` (default 10 ms) the contacts that involve a fixture body are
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

    def __init__(self, *, plant: MultibodyPlant, fixture_bodies: Sequence[BodyIndex | RigidBody],
                 p_WM: np.ndarray,
                 config: ContactMicrophoneConfig | None = None):
        """
        Args:
          plant: the finalized MultibodyPlant whose contact results are connected.
          fixture_bodies: BodyIndex (or RigidBody) list; contacts involving any of them are heard.
          p_WM: microphone position in world, m (3).
          config: the microphone's settings (default: ContactMicrophoneConfig()), validated here.
        """
        super().__init__()
        config = config if config is not None else ContactMicrophoneConfig()
        config.validate()
        contact_sample_period = config.contact_sample_period
        period = 1.0 / config.update_rate
        # A period's samples, plus the one at the chunk time and a spare.
        capacity = math.ceil(period / contact_sample_period - 1e-9) + 2
        builder = DiagramBuilder()
        sampler = builder.AddNamedSystem("fixture_contact_sampler", FixtureContactSampler(
            plant=plant, fixture_bodies=fixture_bodies, p_WM=p_WM, period=contact_sample_period,
            capacity=capacity, attenuation_length=config.attenuation_length))
        self.synthesizer = builder.AddNamedSystem("sound_synthesizer", ContactSoundSynthesizer(
            sample_capacity=capacity, config=config))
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
