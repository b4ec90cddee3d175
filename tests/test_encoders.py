"""Tests for mimictouch_drake.learning.encoders: the Encoders interface (random, save/load, embed)."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest
import torch

from mimictouch_drake.learning.byol import BYOL
from mimictouch_drake.learning.encoders import PROFILES, Encoders, EncodersError, _prepared_images

torch.set_num_threads(2)


@pytest.fixture(scope="module")
def encoders():
    return Encoders.random("cpu", seed=0)


@pytest.fixture(scope="module")
def frames():
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, (5, 60, 80, 3), dtype=np.uint8)
    windows = (0.1 * rng.standard_normal((5, 22050))).astype(np.float32)
    return images, windows


def test_random_encoders_shapes_dtypes_and_identity(encoders, frames):
    images, windows = frames
    y_T, y_A = encoders.embed_tactile(images), encoders.embed_audio(windows)
    assert (encoders.tactile_dim, encoders.audio_dim) == (512, 512)
    assert y_T.shape == (5, 512) and y_T.dtype == np.float32
    assert y_A.shape == (5, 512) and y_A.dtype == np.float32
    assert encoders.identity == "random-cpu-0" and encoders.profile == "cpu"
    # different frames give different embeddings (not a constant function)
    assert np.abs(y_T[0] - y_T[1]).max() > 1e-4 and np.abs(y_A[0] - y_A[1]).max() > 1e-4


def test_embeddings_are_deterministic_and_batch_independent(encoders, frames):
    images, windows = frames
    assert np.array_equal(encoders.embed_tactile(images), encoders.embed_tactile(images))
    one_by_one = np.concatenate([encoders.embed_tactile(images[i:i + 1]) for i in range(5)])
    np.testing.assert_allclose(one_by_one, encoders.embed_tactile(images), atol=1e-4)
    one_by_one = np.concatenate([encoders.embed_audio(windows[i:i + 1]) for i in range(5)])
    np.testing.assert_allclose(one_by_one, encoders.embed_audio(windows), atol=1e-4)


def test_random_seed_selects_the_weights(frames):
    images, _ = frames
    a, b = Encoders.random("cpu", seed=1), Encoders.random("cpu", seed=2)
    assert not np.allclose(a.embed_tactile(images), b.embed_tactile(images))
    assert np.array_equal(a.embed_tactile(images), Encoders.random("cpu", seed=1).embed_tactile(images))
    # the same weights as a BYOL learner built with that seed (one weight initialisation)
    learner = BYOL(dataclasses.replace(PROFILES["cpu"].tactile, seed=1))
    np.testing.assert_allclose(learner.embed(images).numpy(), a.embed_tactile(images), atol=1e-5)


def test_save_load_round_trip_gives_identical_embeddings(tmp_path, encoders, frames):
    images, windows = frames
    encoders.save(tmp_path)
    loaded = Encoders.load(tmp_path)
    assert len(loaded.identity) == 64 and int(loaded.identity, 16) >= 0
    assert loaded.identity == Encoders.load(tmp_path).identity
    assert np.array_equal(loaded.embed_tactile(images), encoders.embed_tactile(images))
    assert np.array_equal(loaded.embed_audio(windows), encoders.embed_audio(windows))
    other = tmp_path / "other"
    Encoders.random("cpu", seed=3).save(other)
    assert Encoders.load(other).identity != loaded.identity


def test_channels_last_gives_the_plain_layouts_embeddings_bit_for_bit(tmp_path, encoders, frames):
    """The tactile ResNet runs channels-last (faster on the CPU) and still gives what the plain
    (N, C, H, W) layout gives, bit for bit; its file holds the plain layout, so a file's identity
    does not depend on it."""
    images, _ = frames
    plain = copy.deepcopy(encoders.tactile_encoder).to(memory_format=torch.contiguous_format)
    first = next(m for m in encoders.tactile_encoder.modules() if isinstance(m, torch.nn.Conv2d))
    assert first.weight.is_contiguous(memory_format=torch.channels_last)
    assert not first.weight.is_contiguous()
    for batch in (images[:1], images):
        with torch.inference_mode():
            expected = plain(_prepared_images(batch, 128)).numpy()
        assert np.array_equal(encoders.embed_tactile(batch), expected)
    encoders.save(tmp_path)
    state = torch.load(tmp_path / "encoders.pt", weights_only=False)["tactile_state"]
    assert all(v.is_contiguous() for v in state.values())


def test_corrupted_or_missing_file_names_the_file(tmp_path, encoders):
    with pytest.raises(EncodersError, match="encoders.pt: no encoders file"):
        Encoders.load(tmp_path)
    path = encoders.save(tmp_path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(EncodersError, match="encoders.pt: not a readable encoders file"):
        Encoders.load(tmp_path)
    torch.save({"format": "something else"}, path)
    with pytest.raises(EncodersError, match="format: expected 'mimictouch_drake.encoders'"):
        Encoders.load(tmp_path)


def test_weights_that_do_not_fit_the_config_are_an_error(tmp_path, encoders):
    path = encoders.save(tmp_path)
    state = torch.load(path, weights_only=True)
    state["tactile_config"]["backbone"] = "resnet50"
    torch.save(state, path)
    with pytest.raises(EncodersError, match="tactile_state: does not fit the tactile config"):
        Encoders.load(tmp_path)
    state["tactile_config"]["backbone"] = "resnet18"
    state["audio_config"]["no_such_field"] = 1
    torch.save(state, path)
    with pytest.raises(EncodersError, match=r"audio_config: unknown BYOLAConfig fields \['no_such_field'\]"):
        Encoders.load(tmp_path)


def test_bad_inputs_are_named(encoders):
    with pytest.raises(ValueError, match="tactile images: expected uint8"):
        encoders.embed_tactile(np.zeros((1, 8, 8, 3), np.float32))
    with pytest.raises(ValueError, match=r"audio windows: expected \(N, 22050\)"):
        encoders.embed_audio(np.zeros((1, 1000), np.float32))
    with pytest.raises(TypeError, match="audio windows: expected dtype float32"):
        encoders.embed_audio(np.zeros((1, 22050), np.float64))
    with pytest.raises(ValueError, match="profile: expected one of"):
        Encoders.random("gpu")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_embeddings_match_cpu(tmp_path, encoders, frames):
    images, windows = frames
    encoders.save(tmp_path)
    cuda = Encoders.load(tmp_path, device="cuda")
    np.testing.assert_allclose(cuda.embed_tactile(images), encoders.embed_tactile(images), atol=1e-3)
    np.testing.assert_allclose(cuda.embed_audio(windows), encoders.embed_audio(windows), atol=1e-3)
