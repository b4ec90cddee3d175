"""WithEncoders: a system that reads the embeddings y_T and y_A, with the encoders that make them.

The kNN policy, MULSA and a residual policy without a kNN base all read the tactile and audio
embeddings; on the robot those come from the TactileEncoder and the AudioEncoder. `WithEncoders`
builds the Diagram of the two encoders feeding the system's `y_T` and `y_A`: its inputs are the
system's other inputs and the encoders' `tactile.image` and `audio.window`; its outputs are the
system's outputs and, when asked, the embeddings themselves (for a residual policy on top).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem

if TYPE_CHECKING:
    from mimictouch_drake.learning.encoders import Encoders

EMBEDDINGS = ("y_T", "y_A")


def WithEncoders(system: LeafSystem, encoders: Encoders, *, name: str,
                 export_embeddings: bool) -> Diagram:
    """The Diagram `name` of `system` with its encoders (see the module docstring). Raises
    ValueError when `system` has no `y_T` or `y_A` input."""
    from mimictouch_drake.systems.audio_encoder import AudioEncoder
    from mimictouch_drake.systems.tactile_encoder import TactileEncoder

    missing = [p for p in EMBEDDINGS if not system.HasInputPort(p)]
    if missing:
        raise ValueError(f"WithEncoders: {system.get_name() or type(system).__name__} has no "
                         f"input port {', '.join(missing)}")
    builder = DiagramBuilder()
    tactile = builder.AddNamedSystem("tactile_encoder", TactileEncoder(encoders))
    audio = builder.AddNamedSystem("audio_encoder", AudioEncoder(encoders))
    builder.AddNamedSystem(system.get_name() or name, system)
    builder.Connect(tactile.GetOutputPort("y_T"), system.GetInputPort("y_T"))
    builder.Connect(audio.GetOutputPort("y_A"), system.GetInputPort("y_A"))
    for i in range(system.num_input_ports()):
        port = system.get_input_port(i)
        if port.get_name() not in EMBEDDINGS:
            builder.ExportInput(port, port.get_name())
    builder.ExportInput(tactile.GetInputPort("tactile.image"), "tactile.image")
    builder.ExportInput(audio.GetInputPort("audio.window"), "audio.window")
    for i in range(system.num_output_ports()):
        port = system.get_output_port(i)
        builder.ExportOutput(port, port.get_name())
    if export_embeddings:
        builder.ExportOutput(tactile.GetOutputPort("y_T"), "y_T")
        builder.ExportOutput(audio.GetOutputPort("y_A"), "y_A")
    diagram = builder.Build()
    diagram.set_name(name)
    return diagram
