"""AudioEncoder: a 0.5 s microphone window in, its embedding y_A out."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from mimictouch_drake.learning.encoders import Encoders


class AudioEncoder(LeafSystem):
    """y_A = encoders.embed_audio(window): the BYOL-A embedding of the latest audio window.

    The output depends on the input port only, so Drake's cache keeps it until the microphone
    publishes a new window (every 1/15 s): computed once per window, without an extra period of lag.

    .. pydrake_system::

        name: AudioEncoder
        input_ports:
        - audio.window
        output_ports:
        - y_A
    """

    def __init__(self, encoders: Encoders):
        super().__init__()
        self._encoders = encoders
        self._window = self.DeclareVectorInputPort("audio.window", encoders.audio_config.window_samples)
        self.DeclareVectorOutputPort("y_A", encoders.audio_dim, self._calc,
                                     prerequisites_of_calc={self.input_port_ticket(
                                         self._window.get_index())})

    def _calc(self, context, output):
        window = self._window.Eval(context).astype(np.float32)
        output.SetFromVector(self._encoders.embed_audio(window[None])[0])
