"""Tests for mimictouch_drake.learning.byol (torch only, CPU, 2 threads)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mimictouch_drake.learning.byol import (BYOL, BYOLConfig, TactileAugment, gaussian_blur,
                                            resize_square, to_float_images)

torch.set_num_threads(2)

N_CLASSES = 4


def make_tactile_set(n_per_class: int = 16, size: int = 64, seed: int = 0):
    """Synthetic GelSight-like images: a tinted noisy background and a bright band whose position is the class."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float64)
    images, labels = [], []
    for label in range(N_CLASSES):
        centre = (label + 0.5) * size / N_CLASSES
        for _ in range(n_per_class):
            angle = np.deg2rad(rng.uniform(-10.0, 10.0))
            offset = centre + rng.uniform(-2.0, 2.0)
            # signed distance to a near-vertical line through (offset, size / 2)
            dist = (xx - offset) * np.cos(angle) + (yy - size / 2) * np.sin(angle)
            band = np.exp(-0.5 * (dist / 2.5) ** 2)
            background = np.array([90.0, 110.0, 100.0]) + rng.normal(0.0, 4.0, (size, size, 3))
            image = background + 140.0 * band[..., None]
            images.append(np.clip(image, 0, 255).astype(np.uint8))
            labels.append(label)
    return np.stack(images), np.array(labels)


# ---------------------------------------------------------------- augmentations


def test_augment_preserves_flat_colour_and_size():
    cfg = BYOLConfig(image_size=48, blur_probability=(1.0, 1.0), blur_sigma=(1.5, 2.0))
    flat = np.empty((60, 80, 3), dtype=np.uint8)
    flat[...] = (200, 40, 120)  # strongly coloured: a grayscale or jitter bug would move every channel
    out = TactileAugment(cfg, seed=3)(np.stack([flat] * 4))
    assert out.shape == (4, 3, 48, 48)
    per_channel = out.mean(dim=(0, 2, 3)) * 255.0
    assert torch.allclose(per_channel, torch.tensor([200.0, 40.0, 120.0]), atol=1.0)
    # blur and crop of a flat image stay flat everywhere, not only on average
    assert (out * 255.0 - torch.tensor([200.0, 40.0, 120.0]).view(1, 3, 1, 1)).abs().max() < 1.0


def test_augment_accepts_float_tensor_and_blur_smooths():
    cfg = BYOLConfig(image_size=32)
    x = torch.zeros(2, 3, 40, 40)
    x[:, :, :, 20:] = 1.0  # step edge
    out = TactileAugment(cfg, seed=0)(x)
    assert out.shape == (2, 3, 32, 32) and out.dtype == torch.float32
    blurred = gaussian_blur(x[0], sigma=2.0)
    assert blurred[:, :, 19].min() > 0.05 and blurred[:, :, 19].max() < 0.95  # edge spread out
    assert torch.allclose(blurred.mean(), x[0].mean(), atol=1e-3)


def test_augment_is_deterministic_given_seed():
    cfg = BYOLConfig(image_size=40)
    images, _ = make_tactile_set(n_per_class=2, size=64)
    a = TactileAugment(cfg, seed=7)(images)
    b = TactileAugment(cfg, seed=7)(images)
    c = TactileAugment(cfg, seed=8)(images)
    assert torch.equal(a, b)
    assert not torch.allclose(a, c)
    g1, g2 = torch.Generator().manual_seed(1), torch.Generator().manual_seed(1)
    aug = TactileAugment(cfg, seed=0)
    assert torch.equal(aug(images, generator=g1), aug(images, generator=g2))


def test_augment_crops_are_small_and_centre_biased():
    # A bright border pixel ring: with crop area >= 0.8 and the centre near the middle, the
    # inner content (a marker at the image centre) always stays near the output centre.
    cfg = BYOLConfig(image_size=64, blur_probability=(0.0, 0.0), crop_scale=(0.8, 1.0))
    image = np.zeros((64, 64, 3), dtype=np.uint8)
    image[30:34, 30:34] = 255
    out = TactileAugment(cfg, seed=0)(np.stack([image] * 16))
    for view in out:
        mass = view[0]
        ys, xs = torch.meshgrid(torch.arange(64.0), torch.arange(64.0), indexing="ij")
        cy, cx = (mass * ys).sum() / mass.sum(), (mass * xs).sum() / mass.sum()
        assert abs(cy - 31.5) < 3.0 and abs(cx - 31.5) < 3.0


# ---------------------------------------------------------------- model


@pytest.fixture(scope="module")
def small_cfg():
    return BYOLConfig(image_size=64, projector_hidden_dim=256, predictor_hidden_dim=256,
                      projector_output_dim=64, seed=0)


def test_ema_update_is_exact(small_cfg):
    model = BYOL(small_cfg)
    with torch.no_grad():  # make online differ from target, including BN running stats
        for p in model.online_parameters():
            p.add_(torch.randn_like(p))
        for b in model.online_encoder.buffers():
            if b.is_floating_point():
                b.add_(1.5)
    online = [p.detach().clone() for p in
              list(model.online_encoder.parameters()) + list(model.online_projector.parameters())]
    target = [p.detach().clone() for p in model.target_parameters()]
    model.update_target()
    tau = small_cfg.tau
    for p_t, o, t in zip(model.target_parameters(), online, target):
        assert torch.allclose(p_t, tau * t + (1 - tau) * o, atol=1e-6, rtol=0)
    for b_o, b_t in zip(model.online_encoder.buffers(), model.target_encoder.buffers()):
        assert torch.equal(b_o, b_t)
    for b_o, b_t in zip(model.online_projector.buffers(), model.target_projector.buffers()):
        assert torch.equal(b_o, b_t)


def test_target_gets_no_gradients(small_cfg):
    model = BYOL(small_cfg)
    images, _ = make_tactile_set(n_per_class=2)
    v1, v2 = TactileAugment(small_cfg).two_views(images)
    loss = model.loss(v1, v2)
    assert 0.0 <= float(loss.detach()) <= 8.0
    loss.backward()
    assert all(not p.requires_grad and p.grad is None for p in model.target_parameters())
    assert all(p.grad is not None for p in model.online_parameters())


def test_embed_is_deterministic_eval(small_cfg):
    model = BYOL(small_cfg)
    model.train()
    images, _ = make_tactile_set(n_per_class=1)
    e1 = model.embed(images)
    e2 = model.embed(images[:1])
    assert e1.shape == (N_CLASSES, 512)
    assert torch.allclose(e1[:1], e2, atol=1e-5)  # eval mode: no batch-statistics coupling
    assert model.online_encoder.training  # mode restored


def test_pretrained_path_missing_names_file(tmp_path):
    missing = tmp_path / "no_such_weights.pt"
    with pytest.raises(FileNotFoundError, match="no_such_weights.pt"):
        BYOL(BYOLConfig(pretrained_path=str(missing)))


def test_pretrained_path_loads_local_state_dict(tmp_path, small_cfg):
    import torchvision
    torch.manual_seed(123)
    resnet = torchvision.models.resnet18(weights=None)
    path = tmp_path / "local_resnet18.pt"
    torch.save(resnet.state_dict(), path)
    cfg = BYOLConfig(**{**small_cfg.__dict__, "pretrained_path": str(path)})
    model = BYOL(cfg)
    loaded = model.online_encoder[1].conv1.weight
    assert torch.equal(loaded, resnet.conv1.weight)
    assert torch.equal(model.target_encoder[1].conv1.weight, resnet.conv1.weight)


def _positive_beats_negative(model: BYOL, images, labels, cfg) -> float:
    """Fraction of (i, j of another class) with cos(view_a(i), view_b(i)) > cos(view_a(i), view_b(j))."""
    aug = TactileAugment(cfg, seed=1234)
    a = torch.nn.functional.normalize(model.embed(aug(images, view=0)), dim=1)
    b = torch.nn.functional.normalize(model.embed(aug(images, view=1)), dim=1)
    pos = (a * b).sum(dim=1)
    neg = a @ b.T
    other = torch.from_numpy(labels[:, None] != labels[None, :])
    wins = (pos[:, None] > neg) & other
    return float(wins.sum()) / float(other.sum())


STEPS = 80
BATCH = 16
PER_PHASE = 8


@pytest.fixture(scope="module")
def simulated_frames(tmp_path_factory):
    """Tactile frames of two simulated human demos, PER_PHASE of each contact phase (ground truth)."""
    from mimictouch_drake import INSERTION_SCENARIOS
    from mimictouch_drake.data.dataset import read_dataset
    from mimictouch_drake.demos.collect import Collect
    from mimictouch_drake.scenario import LoadScenario

    path = tmp_path_factory.mktemp("demos") / "demos.h5"
    scenario = LoadScenario(filename=INSERTION_SCENARIOS, scenario_name="Default")
    Collect("human", scenario, scenario_name="Default", n=2, seed=0, out=path, progress=False)
    trajectories = read_dataset(path, load_raw=False)
    images = np.concatenate([t.tactile for t in trajectories])
    phases = np.concatenate([t.phase for t in trajectories])
    rng = np.random.default_rng(0)
    pick = np.concatenate([rng.choice(np.flatnonzero(phases == p), PER_PHASE, replace=False)
                           for p in range(4)])
    # Squared to 80 x 80 once here (as the encoder squares every frame), so that the augmentations
    # crop and blur small images.
    small = resize_square(to_float_images(images[pick]), 80)
    small = (small * 255.0).round().to(torch.uint8).permute(0, 2, 3, 1).numpy()
    return small, phases[pick].astype(np.int64)


@pytest.mark.slow
def test_training_reduces_loss_and_beats_a_random_encoder_on_simulated_frames(simulated_frames):
    # Real simulated GelSight frames of the four contact phases: here a random-init ResNet keeps two
    # views of one frame closer than frames of other phases only ~57 % of the time (on the synthetic
    # bands above it already scored ~100 %, so they could not show what training adds). Stronger
    # (still blur/crop only) augmentations than the defaults: view 1 always heavily blurred, view 2 never.
    cfg = BYOLConfig(image_size=64, projector_hidden_dim=256, predictor_hidden_dim=256,
                     projector_output_dim=64, crop_scale=(0.5, 1.0), blur_sigma=(1.5, 3.0),
                     blur_probability=(1.0, 0.0), seed=0)
    images, labels = simulated_frames
    random_scores = [_positive_beats_negative(BYOL(BYOLConfig(**{**cfg.__dict__, "seed": s})),
                                              images, labels, cfg) for s in (0, 1, 2)]
    model = BYOL(cfg)
    augment = TactileAugment(cfg, seed=5)
    optimizer = model.make_optimizer()
    rng = np.random.default_rng(0)
    losses = []
    for _ in range(STEPS):
        batch = images[rng.choice(len(images), size=BATCH, replace=False)]
        losses.append(model.training_step(batch, augment, optimizer))
    first, last = np.mean(losses[:5]), np.mean(losses[-5:])
    assert last < 0.8 * first, (first, last)
    trained = _positive_beats_negative(model, images, labels, cfg)
    assert trained > max(random_scores) + 0.03, (trained, random_scores)
