"""TactileEncoder: a tactile image in, its embedding y_T out."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import Value
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageRgb8U

from mimictouch_drake.learning.encoders import Encoders


class TactileEncoder(LeafSystem):
    """y_T = encoders.embed_tactile(image): the BYOL tactile embedding of the current frame.

    The output depends on the input port only (not on time or state), so Drake's cache keeps it
    until a new frame arrives: upstream of a 15 Hz tactile sensor it is computed once per frame, in
    the same step the frame appears (no extra period of lag).

    .. pydrake_system::

        name: TactileEncoder
        input_ports:
        - tactile.image
        output_ports:
        - y_T
    """

    def __init__(self, encoders: Encoders):
        super().__init__()
        self._encoders = encoders
        self._image = self.DeclareAbstractInputPort("tactile.image", Value(ImageRgb8U()))
        self.DeclareVectorOutputPort("y_T", encoders.tactile_dim, self._calc,
                                     prerequisites_of_calc={self.input_port_ticket(
                                         self._image.get_index())})

    def _calc(self, context, output):
        image = self._image.Eval(context)
        if image.width() == 0 or image.height() == 0:
            raise ValueError(f"TactileEncoder: tactile.image is empty ({image.width()} x "
                             f"{image.height()}); connect the station's tactile.image")
        frame = np.array(image.data[:, :, :3])  # a writable copy of the read-only Drake buffer
        output.SetFromVector(self._encoders.embed_tactile(frame[None])[0])
