"""The simulated piezo contact microphone at the base of the hole.

  microphone.py               ContactMicrophone (Diagram): the sampler feeding the synthesizer
  config.py                   ContactMicrophoneConfig (the scenario's `microphone`), for both systems
  fixture_contact_sampler.py  FixtureContactSampler: the fixture's contacts as force and slip levels
  sound_synthesizer.py        ContactSoundSynthesizer: each 1/15 s of audio from those levels
  synthesis.py                the DSP: resonant modes, friction noise, impulses (numpy, scipy, numba)
"""
