"""Drake tests of the TactileEncoder and AudioEncoder LeafSystems."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from pydrake.common.value import Value
from pydrake.systems.sensors import ImageRgb8U

from mimictouch_drake.learning.encoders import Encoders
from mimictouch_drake.systems.audio_encoder import AudioEncoder
from mimictouch_drake.systems.tactile_encoder import TactileEncoder

torch.set_num_threads(2)


@pytest.fixture(scope="module")
def encoders():
    return Encoders.random("cpu", seed=0)


def _counting(encoders, name):
    """Counts calls of the encoders' real `name` method (to see when the system recomputes)."""
    calls = []
    real = getattr(encoders, name)

    def counted(x):
        calls.append(len(x))
        return real(x)

    return counted, calls


def test_tactile_encoder_outputs_the_embedding_and_caches_it(encoders, monkeypatch):
    rng = np.random.default_rng(1)
    frame = rng.integers(0, 256, (240, 320, 3), dtype=np.uint8)
    image = ImageRgb8U(320, 240)
    image.mutable_data[:] = frame
    system = TactileEncoder(encoders)
    assert system.get_input_port().get_name() == "tactile.image"
    assert system.get_output_port().size() == encoders.tactile_dim
    context = system.CreateDefaultContext()
    system.get_input_port().FixValue(context, Value(image))
    counted, calls = _counting(encoders, "embed_tactile")
    monkeypatch.setattr(encoders, "embed_tactile", counted)
    y = system.get_output_port().Eval(context)
    np.testing.assert_array_equal(y, encoders.embed_tactile(frame[None])[0])
    context.SetTime(0.5)  # time passes, the frame does not change: the cached value stands
    np.testing.assert_array_equal(system.get_output_port().Eval(context), y)
    assert calls == [1, 1]  # once for the port, once for the check above
    frame2 = rng.integers(0, 256, (240, 320, 3), dtype=np.uint8)
    image.mutable_data[:] = frame2
    system.get_input_port().FixValue(context, Value(image))  # a new frame: computed again
    np.testing.assert_array_equal(system.get_output_port().Eval(context),
                                  encoders.embed_tactile(frame2[None])[0])


def test_audio_encoder_outputs_the_embedding_and_caches_it(encoders, monkeypatch):
    window = (0.05 * np.random.default_rng(2).standard_normal(22050)).astype(np.float32)
    system = AudioEncoder(encoders)
    assert system.get_input_port().get_name() == "audio.window"
    assert system.get_input_port().size() == 22050
    context = system.CreateDefaultContext()
    system.get_input_port().FixValue(context, window.astype(np.float64))
    counted, calls = _counting(encoders, "embed_audio")
    monkeypatch.setattr(encoders, "embed_audio", counted)
    y = system.get_output_port().Eval(context)
    assert y.shape == (encoders.audio_dim,)
    np.testing.assert_array_equal(y, encoders.embed_audio(window[None])[0])
    context.SetTime(1.0)
    np.testing.assert_array_equal(system.get_output_port().Eval(context), y)
    assert calls == [1, 1]
    # deterministic: a second system and context give the same value
    other = AudioEncoder(encoders)
    other_context = other.CreateDefaultContext()
    other.get_input_port().FixValue(other_context, window.astype(np.float64))
    np.testing.assert_array_equal(other.get_output_port().Eval(other_context), y)


def test_empty_image_is_a_clear_error(encoders):
    system = TactileEncoder(encoders)
    context = system.CreateDefaultContext()
    system.get_input_port().FixValue(context, Value(ImageRgb8U()))
    with pytest.raises(ValueError, match="tactile.image is empty"):
        system.get_output_port().Eval(context)
