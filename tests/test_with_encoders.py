"""WithEncoders: the encoders feed a system's y_T and y_A; its other ports pass through."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.common.value import Value
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageRgb8U

from mimictouch_drake.learning.encoders import Encoders
from mimictouch_drake.policies.with_encoders import WithEncoders


class _SumOfEmbeddings(LeafSystem):
    """y_T, y_A, X_WE in; the sums of the embeddings out."""

    def __init__(self, nT, nA, *, audio=True):
        super().__init__()
        self.DeclareVectorInputPort("y_T", nT)
        if audio:
            self.DeclareVectorInputPort("y_A", nA)
        self.DeclareAbstractInputPort("X_WE", Value(RigidTransform()))
        self.DeclareVectorOutputPort("sums", 2, self._sums)

    def _sums(self, context, output):
        y_A = self.GetInputPort("y_A").Eval(context) if self.HasInputPort("y_A") else [0.0]
        output.SetFromVector([np.sum(self.GetInputPort("y_T").Eval(context)), np.sum(y_A)])


def test_the_encoders_feed_the_embeddings_and_the_other_ports_pass_through():
    encoders = Encoders.random(profile="cpu", seed=0)
    system = _SumOfEmbeddings(encoders.tactile_dim, encoders.audio_dim)
    diagram = WithEncoders(system, encoders, name="summed", export_embeddings=True)
    assert diagram.get_name() == "summed"
    assert [diagram.get_input_port(i).get_name() for i in range(diagram.num_input_ports())] == [
        "X_WE", "tactile.image", "audio.window"]
    assert [diagram.get_output_port(i).get_name() for i in range(diagram.num_output_ports())] == [
        "sums", "y_T", "y_A"]
    context = diagram.CreateDefaultContext()
    rng = np.random.default_rng(0)
    image = ImageRgb8U(320, 240)
    image.mutable_data[:] = rng.integers(0, 256, image.data.shape, dtype=np.uint8)
    diagram.GetInputPort("tactile.image").FixValue(context, image)
    diagram.GetInputPort("audio.window").FixValue(context, rng.normal(0, 0.05, 22050))
    diagram.GetInputPort("X_WE").FixValue(context, RigidTransform())
    y_T = diagram.GetOutputPort("y_T").Eval(context)
    y_A = diagram.GetOutputPort("y_A").Eval(context)
    np.testing.assert_allclose(diagram.GetOutputPort("sums").Eval(context),
                               [np.sum(y_T), np.sum(y_A)], rtol=1e-6)
    without = WithEncoders(_SumOfEmbeddings(encoders.tactile_dim, encoders.audio_dim), encoders,
                           name="summed", export_embeddings=False)
    assert without.num_output_ports() == 1


def test_a_system_without_an_embedding_input_is_refused_by_name():
    encoders = Encoders.random(profile="cpu", seed=0)
    with pytest.raises(ValueError, match="no input port y_A"):
        WithEncoders(_SumOfEmbeddings(encoders.tactile_dim, encoders.audio_dim, audio=False),
                     encoders, name="x", export_embeddings=True)
