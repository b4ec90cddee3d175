"""BYOL for GelSight tactile images (MimicTouch, section 3.2 and appendix "Representation Learning").

Bootstrap Your Own Latent (Grill et al., 2020): an online network (encoder f, projector g, predictor q)
learns to predict the projection of a second augmented view made by a target network (encoder and
projector) whose weights are an exponential moving average (EMA) of the online ones. After training only
the online encoder is kept and used as a feature extractor (``BYOL.embed``).

Tactile-specific choices from the paper: the image is scaled to a square (256 x 256 in the paper) for a
standard ResNet; augmentations are Gaussian blur and small centre-biased resized crops ONLY, because
colour jitter or grayscale would change the tactile signal itself; the embedding is 2048-d (ResNet-50).
On CPUs the default here is ResNet-18 (512-d) at 128 x 128.

Target-network normalisation (a documented choice): the target network runs in the same mode as the
module. In training mode its BatchNorm layers use *batch statistics*, as in the original BYOL, always under
``torch.no_grad()`` and with ``requires_grad=False`` on every target parameter, so it never receives
gradients. Its running statistics are not learned on their own: ``update_target`` copies every buffer
(BatchNorm running mean/var, counters) from the online network.

Pretrained weights are never downloaded: the torchvision ResNet is built with ``weights=None``; give
``pretrained_path`` to load a local ``state_dict`` file instead.

torch / torchvision only; no Drake imports.
"""

from __future__ import annotations

import abc
import copy
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Optional, Sequence, Tuple, Union

import numpy as np
import torch
import torch.nn.functional as F
import torchvision
from torch import nn

ImageInput = Union[np.ndarray, torch.Tensor]

FEATURE_DIMS = {"resnet18": 512, "resnet50": 2048}
# ImageNet statistics, the convention for torchvision ResNets (and any ImageNet-pretrained local file).
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


@dataclass
class BYOLConfig:
    """Every BYOL hyperparameter, with defaults (BYOL's unless the paper or a CPU budget says otherwise)."""

    backbone: str = "resnet18"  # "resnet18" (512-d, CPU default) or "resnet50" (2048-d, the paper's)
    image_size: int = 128  # square side fed to the encoder; the paper uses 256
    projector_hidden_dim: int = 4096  # projector MLP hidden width (BYOL)
    projector_output_dim: int = 256  # projection size (BYOL)
    predictor_hidden_dim: int = 4096  # predictor MLP hidden width (BYOL)
    tau: float = 0.99  # EMA rate: target = tau * target + (1 - tau) * online (BYOL-A / paper setting)
    lr: float = 3e-4  # Adam learning rate (BYOL-A reference config)
    weight_decay: float = 0.0  # Adam weight decay
    blur_probability: Tuple[float, float] = (1.0, 0.1)  # blur chance for view 1 and view 2 (BYOL's T, T')
    blur_sigma: Tuple[float, float] = (0.1, 2.0)  # Gaussian blur sigma range in output pixels (BYOL)
    crop_scale: Tuple[float, float] = (0.8, 1.0)  # crop area as a fraction of the image ("small" crops)
    crop_center_jitter: float = 0.25  # crop centre moves at most this fraction of the free margin
    normalize_imagenet: bool = True  # subtract ImageNet mean / divide std inside the encoder
    seed: int = 0  # seeds weight init and the augmentation generator
    pretrained_path: Optional[str] = None  # local torchvision-style state_dict for the backbone, or None
    device: str = "cpu"  # "cpu", "cuda", "cuda:0", ... or "auto" (cuda when available)

    def __post_init__(self) -> None:
        if self.backbone not in FEATURE_DIMS:
            raise ValueError(f"backbone: expected one of {sorted(FEATURE_DIMS)}, got {self.backbone!r}")
        if self.image_size < 16:
            raise ValueError(f"image_size: expected >= 16, got {self.image_size}")
        if not 0.0 <= self.tau <= 1.0:
            raise ValueError(f"tau: expected in [0, 1], got {self.tau}")
        lo, hi = self.crop_scale
        if not 0.0 < lo <= hi <= 1.0:
            raise ValueError(f"crop_scale: expected 0 < low <= high <= 1, got {self.crop_scale}")
        lo, hi = self.blur_sigma
        if not 0.0 < lo <= hi:
            raise ValueError(f"blur_sigma: expected 0 < low <= high, got {self.blur_sigma}")
        if any(not 0.0 <= p <= 1.0 for p in self.blur_probability) or len(self.blur_probability) != 2:
            raise ValueError(f"blur_probability: expected two values in [0, 1], got {self.blur_probability}")
        if not 0.0 <= self.crop_center_jitter <= 1.0:
            raise ValueError(f"crop_center_jitter: expected in [0, 1], got {self.crop_center_jitter}")

    @property
    def feature_dim(self) -> int:
        return FEATURE_DIMS[self.backbone]


def resolve_device(device: str) -> torch.device:
    """Turn a config device string into a torch.device; "auto" picks CUDA only if it is available."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dev = torch.device(device)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise RuntimeError(f"device: {device!r} requested but CUDA is not available")
    return dev


def to_float_images(images: ImageInput) -> torch.Tensor:
    """uint8 HxWx3 / NxHxWx3 numpy (0-255) or float 3xHxW / Nx3xHxW tensor (0-1) -> float N x 3 x H x W."""
    if isinstance(images, np.ndarray):
        if images.dtype != np.uint8:
            raise TypeError(f"numpy images: expected dtype uint8, got {images.dtype}")
        if images.ndim == 3:
            images = images[None]
        if images.ndim != 4 or images.shape[-1] != 3:
            raise ValueError(f"numpy images: expected H x W x 3 or N x H x W x 3, got {images.shape}")
        return torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2).float() / 255.0
    if isinstance(images, torch.Tensor):
        if not images.is_floating_point():
            raise TypeError(f"tensor images: expected a float tensor in [0, 1], got {images.dtype}")
        if images.ndim == 3:
            images = images[None]
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(f"tensor images: expected 3 x H x W or N x 3 x H x W, got {tuple(images.shape)}")
        return images
    raise TypeError(f"images: expected numpy uint8 or torch float tensor, got {type(images).__name__}")


def resize_square(images: torch.Tensor, size: int) -> torch.Tensor:
    """Resize N x 3 x H x W to N x 3 x size x size (bilinear, antialiased); aspect is not kept (as the paper)."""
    if images.shape[-2:] == (size, size):
        return images
    return F.interpolate(images, size=(size, size), mode="bilinear", align_corners=False, antialias=True)


def gaussian_blur(image: torch.Tensor, sigma: float) -> torch.Tensor:
    """Separable Gaussian blur of one 3 x H x W (or N x 3 x H x W) image; reflect padding keeps flat images flat."""
    squeeze = image.ndim == 3
    x = image[None] if squeeze else image
    radius = max(1, int(math.ceil(3.0 * sigma)))
    radius = min(radius, x.shape[-1] - 1, x.shape[-2] - 1)  # reflect padding needs pad < size
    coords = torch.arange(-radius, radius + 1, dtype=x.dtype, device=x.device)
    kernel = torch.exp(-0.5 * (coords / sigma) ** 2)
    kernel = kernel / kernel.sum()
    c = x.shape[1]
    kx = kernel.view(1, 1, 1, -1).repeat(c, 1, 1, 1)
    ky = kernel.view(1, 1, -1, 1).repeat(c, 1, 1, 1)
    x = F.conv2d(F.pad(x, (radius, radius, 0, 0), mode="reflect"), kx, groups=c)
    x = F.conv2d(F.pad(x, (0, 0, radius, radius), mode="reflect"), ky, groups=c)
    return x[0] if squeeze else x


class TactileAugment:
    """Gaussian blur and small centre-biased resized crops, nothing else (no colour jitter, no grayscale).

    Deterministic: random parameters are drawn from a CPU ``torch.Generator`` seeded with ``seed``
    (``config.seed`` by default), or from a generator passed per call. The image ops run on the device of
    the input. Output is float N x 3 x image_size x image_size in [0, 1].
    """

    def __init__(self, config: BYOLConfig, seed: Optional[int] = None) -> None:
        self.config = config
        self.generator = torch.Generator().manual_seed(config.seed if seed is None else seed)

    def _uniform(self, low: float, high: float, generator: torch.Generator) -> float:
        return low + (high - low) * float(torch.rand((), generator=generator))

    def _crop_box(self, height: int, width: int, generator: torch.Generator) -> Tuple[int, int, int, int]:
        """(top, left, h, w): area fraction in crop_scale, image aspect, centre within the jitter margin."""
        scale = self._uniform(*self.config.crop_scale, generator)
        side = math.sqrt(scale)
        h = min(height, max(1, round(side * height)))
        w = min(width, max(1, round(side * width)))
        jitter = self.config.crop_center_jitter
        dy = self._uniform(-1.0, 1.0, generator) * jitter
        dx = self._uniform(-1.0, 1.0, generator) * jitter
        top = round((height - h) / 2.0 * (1.0 + dy))
        left = round((width - w) / 2.0 * (1.0 + dx))
        return top, left, h, w

    def __call__(self, images: ImageInput, view: int = 0,
                 generator: Optional[torch.Generator] = None) -> torch.Tensor:
        """Augment a batch; ``view`` (0 or 1) selects the blur probability of BYOL's T or T'."""
        if view not in (0, 1):
            raise ValueError(f"view: expected 0 or 1, got {view}")
        gen = self.generator if generator is None else generator
        x = to_float_images(images)
        size = self.config.image_size
        p_blur = self.config.blur_probability[view]
        out = []
        for image in x:
            top, left, h, w = self._crop_box(image.shape[-2], image.shape[-1], gen)
            crop = resize_square(image[None, :, top:top + h, left:left + w], size)[0]
            if float(torch.rand((), generator=gen)) < p_blur:
                crop = gaussian_blur(crop, self._uniform(*self.config.blur_sigma, gen))
            out.append(crop.clamp(0.0, 1.0))
        return torch.stack(out)

    def two_views(self, images: ImageInput,
                  generator: Optional[torch.Generator] = None) -> Tuple[torch.Tensor, torch.Tensor]:
        return self(images, view=0, generator=generator), self(images, view=1, generator=generator)


class _Normalize(nn.Module):
    def __init__(self, mean: Sequence[float], std: Sequence[float]) -> None:
        super().__init__()
        self.register_buffer("mean", torch.tensor(mean).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(std).view(1, 3, 1, 1), persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std


def _mlp(in_dim: int, hidden_dim: int, out_dim: int) -> nn.Sequential:
    """BYOL's MLP head: Linear - BatchNorm - ReLU - Linear."""
    return nn.Sequential(nn.Linear(in_dim, hidden_dim), nn.BatchNorm1d(hidden_dim),
                         nn.ReLU(inplace=True), nn.Linear(hidden_dim, out_dim))


def build_backbone(config: BYOLConfig) -> nn.Module:
    """torchvision ResNet with ``weights=None`` and fc replaced by identity; optional local weights."""
    resnet = getattr(torchvision.models, config.backbone)(weights=None)
    resnet.fc = nn.Identity()
    if config.pretrained_path is not None:
        path = Path(config.pretrained_path)
        if not path.is_file():
            raise FileNotFoundError(f"pretrained_path: no such file {str(path)!r}")
        state = torch.load(path, map_location="cpu", weights_only=True)
        if not isinstance(state, dict):
            raise ValueError(f"pretrained_path {str(path)!r}: expected a state_dict, got {type(state).__name__}")
        state = {k: v for k, v in state.items() if not k.startswith("fc.")}
        result = resnet.load_state_dict(state, strict=False)
        if result.missing_keys or result.unexpected_keys:
            raise ValueError(f"pretrained_path {str(path)!r}: not a {config.backbone} state_dict "
                             f"(missing {result.missing_keys[:5]}, unexpected {result.unexpected_keys[:5]})")
    if config.normalize_imagenet:
        return nn.Sequential(_Normalize(IMAGENET_MEAN, IMAGENET_STD), resnet)
    return resnet


def byol_regression_loss(prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Per-sample 2 - 2 cos(prediction, target) on l2-normalised vectors."""
    p = F.normalize(prediction, dim=-1)
    z = F.normalize(target, dim=-1)
    return 2.0 - 2.0 * (p * z).sum(dim=-1)


class BootstrapNetworks(nn.Module, abc.ABC):
    """BYOL's learner around any encoder: online encoder + projector + predictor, EMA target encoder +
    projector, the symmetric loss and the EMA update. `BYOL` (images) and `byol_a.BYOLA` (audio) are
    this with their own encoder and input preparation (`_prepare`)."""

    def __init__(self, config: Any, build_encoder: Callable[[Any], nn.Module]) -> None:
        """`config` has seed, device, feature_dim, projector_hidden_dim, projector_output_dim,
        predictor_hidden_dim, tau, lr and weight_decay; `build_encoder(config)` makes the encoder.
        The weights' initialization depends on `config.seed` only."""
        super().__init__()
        cfg = config
        self.config = cfg
        self.tau, self.lr, self.weight_decay = cfg.tau, cfg.lr, cfg.weight_decay
        torch.manual_seed(cfg.seed)
        self.online_encoder = build_encoder(cfg)
        self.online_projector = _mlp(cfg.feature_dim, cfg.projector_hidden_dim,
                                     cfg.projector_output_dim)
        self.predictor = _mlp(cfg.projector_output_dim, cfg.predictor_hidden_dim,
                              cfg.projector_output_dim)
        self.target_encoder = copy.deepcopy(self.online_encoder)
        self.target_projector = copy.deepcopy(self.online_projector)
        for p in self.target_parameters():
            p.requires_grad_(False)
        self.to(resolve_device(cfg.device))

    @property
    def device(self) -> torch.device:
        return next(self.online_encoder.parameters()).device

    def online_parameters(self) -> Iterator[nn.Parameter]:
        """Parameters the optimizer trains (encoder, projector, predictor)."""
        for module in (self.online_encoder, self.online_projector, self.predictor):
            yield from module.parameters()

    def target_parameters(self) -> Iterator[nn.Parameter]:
        for module in (self.target_encoder, self.target_projector):
            yield from module.parameters()

    def make_optimizer(self) -> torch.optim.Optimizer:
        return torch.optim.Adam(self.online_parameters(), lr=self.lr, weight_decay=self.weight_decay)

    @torch.no_grad()
    def update_target(self) -> None:
        """target = tau * target + (1 - tau) * online for parameters; buffers copied from online."""
        tau = self.tau
        pairs = ((self.online_encoder, self.target_encoder), (self.online_projector, self.target_projector))
        for online, target in pairs:
            for p_o, p_t in zip(online.parameters(), target.parameters()):
                p_t.mul_(tau).add_(p_o.detach(), alpha=1.0 - tau)
            for b_o, b_t in zip(online.buffers(), target.buffers()):
                b_t.copy_(b_o)

    @abc.abstractmethod
    def _prepare(self, x) -> torch.Tensor:
        """Raw input -> encoder input tensor on this module's device (each learner's own)."""

    def loss(self, view1: np.ndarray | torch.Tensor,
             view2: np.ndarray | torch.Tensor) -> torch.Tensor:
        """Symmetric BYOL loss: mean over the batch of (2 - 2 cos) for v1->v2 plus v2->v1.

        The target runs under ``torch.no_grad`` in the module's mode (batch statistics while training).
        """
        v1, v2 = self._prepare(view1), self._prepare(view2)
        if v1.shape[0] < 2 and self.training:
            raise ValueError("loss: BatchNorm in training mode needs a batch of at least 2 samples")
        n = v1.shape[0]
        # Each view is normalised with its own batch statistics (as two separate BYOL forward passes).
        pred = torch.cat([self.predictor(self.online_projector(self.online_encoder(v))) for v in (v1, v2)])
        with torch.no_grad():
            target = torch.cat([self.target_projector(self.target_encoder(v)) for v in (v1, v2)])
        loss_12 = byol_regression_loss(pred[:n], target[n:])
        loss_21 = byol_regression_loss(pred[n:], target[:n])
        return (loss_12 + loss_21).mean()

    def step(self, view1: np.ndarray | torch.Tensor, view2: np.ndarray | torch.Tensor,
             optimizer: torch.optim.Optimizer) -> float:
        """One BYOL step on two views: loss, optimizer step, EMA update; returns the loss."""
        self.train()
        loss = self.loss(view1, view2)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        self.update_target()
        return float(loss.detach())

    @torch.no_grad()
    def embed(self, x: np.ndarray | torch.Tensor) -> torch.Tensor:
        """Online encoder features (N x feature_dim), eval mode, no grad; the previous mode is restored."""
        was_training = self.online_encoder.training
        self.online_encoder.eval()
        try:
            return self.online_encoder(self._prepare(x))
        finally:
            self.online_encoder.train(was_training)


class BYOL(BootstrapNetworks):
    """BYOL on tactile images: a torchvision ResNet encoder (see `BootstrapNetworks`)."""

    def __init__(self, config: Optional[BYOLConfig] = None) -> None:
        super().__init__(config if config is not None else BYOLConfig(), build_backbone)

    def _prepare(self, images: ImageInput) -> torch.Tensor:
        x = to_float_images(images).to(self.device)
        return resize_square(x, self.config.image_size)

    def training_step(self, images: ImageInput, augment: TactileAugment,
                      optimizer: torch.optim.Optimizer) -> float:
        """One BYOL step on a batch of raw images: two augmented views, then `step`."""
        view1, view2 = augment.two_views(images)
        return self.step(view1, view2, optimizer)
