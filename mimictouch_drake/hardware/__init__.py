"""The hardware side of the station: the Panda and its hand over LCM (Drake's Franka drivers), the
GelSight Mini camera and the contact microphone, and replay sources for recordings.

  station.py              HardwareStation: the same exported ports as the simulated station
  config.py               HardwareConfig: the scenario's `hardware` section
  panda_command_guard.py  PandaCommandGuard: limits, watchdog, expiry stamps, publishes commands
  panda_hand_command.py   PandaHandCommandSender: validated lcmt_schunk_wsg_command messages
  gelsight_camera.py      GelSightCamera: frames -> tactile.image (15 Hz), background at start
  microphone_source.py    MicrophoneSource: audio input -> audio.window / audio.chunk
  frame_sources.py        camera (cv2.VideoCapture), video file, image folder, in-process queue
  audio_sources.py        input device (sounddevice), WAV file, in-process queue, resampler
  lcm_bus.py              MakeLcm and the clock that stamps messages

The sim-as-hardware bench that speaks the drivers' protocol is in `bench/`.
"""
