"""ContactSoundSynthesizer: the contact microphone's audio, chunk by chunk, from contact samples."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Context, DiscreteValues, LeafSystem

from mimictouch_drake.sensors.microphone.config import ContactMicrophoneConfig
from mimictouch_drake.sensors.microphone.fixture_contact_sampler import UnpackContactSamples
from mimictouch_drake.sensors.microphone.synthesis import (friction_filter, friction_noise,
                                                           impulse_train, interpolated_envelope,
                                                           resonator_coefficients, ring_modes)


class ContactSoundSynthesizer(LeafSystem):
    """Every `1 / update_rate` synthesizes the next chunk of `sample_rate / update_rate` samples
    (2,940), vectorized, from the contact samples (a FixtureContactSampler's `contact_samples`)
    taken in the last period:

    - each rise of the normal force between consecutive samples by more than `impact_threshold`
      is an impulse of `impact_gain` per N that rings the fixture modes (two-pole resonators);
    - `friction_gain * drive`, linearly interpolated across the chunk, is the RMS of the friction
      noise (white noise band-passed to `friction_band`);
    - white noise of RMS `noise_floor` lies under both. The result is clipped to the converter's
      full scale [-1, 1].

    All filter states are carried in discrete state, so the stream is continuous across chunks,
    and the noise of chunk k is drawn from `np.random.default_rng([seed, k])` (k = 0 is the
    pre-roll that fills the first window), so the same seed gives the same samples. Chunk k,
    computed at time t_k, covers the audio of [t_k - 1/update_rate, t_k).

    Outputs: `audio_window` is the latest `window_duration` of audio (22,050 samples), the previous
    window shifted by one chunk with the new chunk at its end; `audio_chunk` is the newest chunk.
    Samples in full scale.

    .. pydrake_system::

        name: ContactSoundSynthesizer
        input_ports:
        - contact_samples
        output_ports:
        - audio_window
        - audio_chunk

    The sampler's buffer must hold every sample of one period (its capacity at least
    `period / contact_sample_period`).
    """

    def __init__(self, *, sample_capacity: int,
                 config: ContactMicrophoneConfig | None = None):
        """
        Args:
          sample_capacity: the capacity of the connected sampler's ring buffer.
          config: the microphone's settings (rates, window, seed, modes, gains, noise floor);
            its `contact_sample_period` and `attenuation_length` are the sampler's.
        """
        super().__init__()
        config = config if config is not None else ContactMicrophoneConfig()
        config.validate()
        if int(sample_capacity) != sample_capacity or sample_capacity < 1:
            raise ValueError(f"ContactSoundSynthesizer: sample_capacity must be an integer >= 1, "
                             f"got {sample_capacity}")
        freqs = np.asarray(config.mode_frequencies, dtype=float)
        decays = np.asarray(config.mode_decay_times, dtype=float)
        amps = np.asarray(config.mode_amplitudes, dtype=float)
        low, high = (float(x) for x in config.friction_band)
        chunk, window = config.chunk_size, config.window_size

        # Constant configuration (never changes during a simulation).
        self._fs = float(config.sample_rate)
        self._chunk_size = chunk
        self._window_size = window
        self.period = 1.0 / config.update_rate
        self._seed = int(config.seed)
        self._impact = (float(config.impact_gain), float(config.impact_threshold))
        self._friction_gain = float(config.friction_gain)
        self._noise_floor = float(config.noise_floor)
        coefficients = [resonator_coefficients(f, d, a, self._fs)
                        for f, d, a in zip(freqs, decays, amps)]
        self._mode_b = np.array([b for b, _ in coefficients])
        self._mode_a = np.array([a for _, a in coefficients])
        self._sos, self._sos_gain = friction_filter((low, high), self._fs)

        # Discrete state. Synthesis: [chunk index, time of last chunk, last force, last envelope,
        # its time, mode filter states, friction filter states].
        self._n_mode_zi = 2 * len(freqs)
        self._sos_zi_shape = (self._sos.shape[0], 2)
        synth0 = np.concatenate(([1.0, -np.inf, 0.0, 0.0, np.nan],
                                 np.zeros(self._n_mode_zi + 2 * self._sos.shape[0])))
        # The first window: the noise floor alone (chunk index 0 of the stream).
        preroll = self._noise_floor * np.random.default_rng(
            [self._seed, 0]).standard_normal(window)
        self._synth = self.DeclareDiscreteState(synth0)
        self._window = self.DeclareDiscreteState(preroll)
        self._chunk = self.DeclareDiscreteState(preroll[-chunk:])

        self._samples = self.DeclareVectorInputPort("contact_samples", 1 + 3 * int(sample_capacity))
        self.DeclareStateOutputPort("audio_window", self._window)
        self.DeclareStateOutputPort("audio_chunk", self._chunk)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self.Synthesize)

    @property
    def chunk_size(self) -> int:
        """New samples per update (sample_rate / update_rate)."""
        return self._chunk_size

    @property
    def window_size(self) -> int:
        """Samples in `audio_window` (window_duration * sample_rate)."""
        return self._window_size

    def Synthesize(self, context: Context, state: DiscreteValues) -> None:
        """The chunk update: synthesizes the next chunk into `state` (public for benchmarks)."""
        t = context.get_time()
        N, fs = self._chunk_size, self._fs
        _, times, all_forces, drives = UnpackContactSamples(self._samples.Eval(context))
        synth = context.get_discrete_state(self._synth).value()
        chunk_index, t_last, last_force, last_env, last_time = synth[:5]
        m = 5 + self._n_mode_zi
        mode_zi = synth[5:m].reshape(-1, 2)
        sos_zi = synth[m:].reshape(self._sos_zi_shape)

        with np.errstate(invalid="ignore"):
            selected = np.flatnonzero((times >= t_last) & (times < t))
        selected = selected[np.argsort(times[selected])]
        ts, forces = times[selected], all_forces[selected]
        t0 = t - N / fs  # the chunk covers [t0, t)
        positions = (ts - t0) * fs

        gain, threshold = self._impact
        rises = np.diff(forces, prepend=last_force) - threshold
        hits = rises > 0
        excitation = impulse_train(np.round(positions[hits]).astype(int),
                                   gain * rises[hits], N)
        modes, mode_zi = ring_modes(excitation, self._mode_b, self._mode_a, mode_zi)

        envelope_values = self._friction_gain * drives[selected]
        if not np.isnan(last_time):
            positions = np.concatenate(([(last_time - t0) * fs], positions))
            envelope_values = np.concatenate(([last_env], envelope_values))
        envelope = interpolated_envelope(positions, envelope_values, N)

        rng = np.random.default_rng([self._seed, int(chunk_index)])
        audio = self._noise_floor * rng.standard_normal(N)
        white = rng.standard_normal(N) if envelope.any() else None
        friction, sos_zi = friction_noise(white, envelope, self._sos, self._sos_gain, sos_zi)
        audio += modes
        audio += friction
        np.clip(audio, -1.0, 1.0, out=audio)

        if len(ts):
            last_force, last_env, last_time = forces[-1], envelope_values[-1], ts[-1]
        state.get_mutable_vector(self._synth).set_value(np.concatenate((
            [chunk_index + 1, t, last_force, last_env, last_time], mode_zi.ravel(),
            sos_zi.ravel())))
        window = state.get_mutable_vector(self._window).get_mutable_value()
        window[:-N] = window[N:]
        window[-N:] = audio
        state.get_mutable_vector(self._chunk).set_value(audio)
