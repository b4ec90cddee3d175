"""MULSA's network: the multimodal behaviour-cloning transformer the paper compares with.

The paper (section 4, "Offline Policy Evaluation") gives MULSA (Li et al., "See, Hear, and
Feel", 2022) the kNN policy's own inputs, the tactile embedding y_T, the audio embedding y_A and
the end-effector pose o_EE, and trains it with the same MSE to output the continuous 6D delta
action. Here, as there, the encoders are frozen: the network sees the embeddings, not the images.

    tokens   each input standardized per dimension (training-set mean and std, stored with the
             weights), projected by its own linear layer to a d_model token, plus a learned
             embedding of which input it is: 3 tokens
    fusion   multi-head self-attention over the 3 tokens, added back to them (the residual
             connection), then layer norm
    head     the 3 fused tokens concatenated, an MLP (ReLU, dropout) to the 6D action in the
             training set's min-max normalized units (`action_mse.py`)

The paper's appendix gives no MULSA hyperparameters (heads, widths, learning rate, epochs); the
defaults of `MulsaConfig` (`mulsa_config.py`) are ours, sized for a 12-20 demonstration library (about 800-1,500
samples) to train in seconds on a CPU. MULSA's own extras (a frame history, an auxiliary phase
loss, discrete actions) are left out: the paper's variant is continuous with the MSE alone.

`MulsaNet.save` / `load_mulsa_net` read and write the network as a torch file with a format and
schema version and the caller's metadata (written atomically, validated on reading).

torch only; no Drake imports.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn

from mimictouch_drake.files import CheckFormat, SaveTorchAtomically
from mimictouch_drake.learning.mulsa_config import MulsaConfig

INPUTS = ("tactile", "audio", "pose")  # the token order
ACTION_SIZE = 6
NET_FORMAT = "mimictouch_drake.mulsa"
NET_SCHEMA_VERSION = 1


class MulsaNet(nn.Module):
    """Per-input tokens, self-attention with a residual connection and layer norm, an MLP head
    (the module docstring). `dims` gives each input's width, e.g. {"tactile": 512, "audio": 512,
    "pose": 6}; `forward` takes {input: (B, dim) float tensor} and returns (B, 6)."""

    def __init__(self, dims: dict[str, int], config: MulsaConfig = MulsaConfig()):
        super().__init__()
        if set(dims) != set(INPUTS) or any(int(dims[m]) < 1 for m in INPUTS):
            raise ValueError(f"MulsaNet: dims: expected a width >= 1 for each of {list(INPUTS)}, "
                             f"got {dims!r}")
        self.dims = {m: int(dims[m]) for m in INPUTS}
        self.config = config
        d = config.d_model
        for m in INPUTS:
            self.register_buffer(f"{m}_mean", torch.zeros(self.dims[m]))
            self.register_buffer(f"{m}_std", torch.ones(self.dims[m]))
        self.project = nn.ModuleDict({m: nn.Linear(self.dims[m], d) for m in INPUTS})
        self.modality = nn.Parameter(0.02 * torch.randn(len(INPUTS), d))
        self.attention = nn.MultiheadAttention(d, config.heads, dropout=config.dropout,
                                               batch_first=True)
        self.norm = nn.LayerNorm(d)
        layers, width = [], len(INPUTS) * d
        for h in config.head_hidden:
            layers += [nn.Linear(width, h), nn.ReLU(), nn.Dropout(config.dropout)]
            width = h
        layers.append(nn.Linear(width, ACTION_SIZE))
        self.head = nn.Sequential(*layers)

    def set_input_statistics(self, inputs: dict[str, np.ndarray]) -> None:
        """Standardizes each input with the mean and std of these (N, dim) training inputs (a
        dimension that does not vary keeps a std of 1)."""
        for m in INPUTS:
            x = np.asarray(inputs[m], dtype=np.float64)
            if x.ndim != 2 or x.shape[1] != self.dims[m] or len(x) == 0:
                raise ValueError(f"{m}: expected (N >= 1, {self.dims[m]}) inputs, got {x.shape}")
            std = x.std(axis=0)
            std[~(std > 1e-8)] = 1.0
            getattr(self, f"{m}_mean").copy_(torch.from_numpy(x.mean(axis=0)))
            getattr(self, f"{m}_std").copy_(torch.from_numpy(std))

    def forward(self, inputs: dict[str, torch.Tensor]) -> torch.Tensor:
        tokens = torch.stack(
            [self.project[m]((inputs[m] - getattr(self, f"{m}_mean")) / getattr(self, f"{m}_std"))
             for m in INPUTS], dim=1) + self.modality
        attended, _ = self.attention(tokens, tokens, tokens, need_weights=False)
        fused = self.norm(tokens + attended)
        return self.head(fused.flatten(1))

    def predict(self, inputs: dict[str, np.ndarray]) -> np.ndarray:
        """(N, 6) float64 outputs for {input: (N, dim)} arrays, in eval mode, without gradients."""
        device = next(self.parameters()).device
        was_training = self.training
        self.eval()
        try:
            with torch.inference_mode():
                x = {m: torch.as_tensor(np.asarray(inputs[m], dtype=np.float32), device=device)
                     for m in INPUTS}
                return self(x).double().cpu().numpy()
        finally:
            self.train(was_training)

    def save(self, path: Path | str, metadata: dict) -> Path:
        """Writes the network, its configuration and `metadata` (plain values) atomically."""
        state = {"format": NET_FORMAT, "schema_version": NET_SCHEMA_VERSION, "dims": self.dims,
                 "config": self.config.asdict(), "metadata": metadata,
                 "state_dict": {k: v.detach().cpu() for k, v in self.state_dict().items()}}
        return SaveTorchAtomically(path, state)


def load_mulsa_net(path: Path | str) -> tuple[MulsaNet, dict]:
    """(network in eval mode, metadata) from a file `MulsaNet.save` wrote; ValueError naming the
    file and what is wrong otherwise."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such MULSA model file (train one with `mimictouch "
                         "train-mulsa`)")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises several types for a truncated or foreign file
        raise ValueError(f"{path}: not a readable MULSA model file (truncated or corrupt?): "
                         f"{type(e).__name__}: {e}") from None
    if not isinstance(state, dict):
        raise ValueError(f"{path}: expected a MULSA model file, got a {type(state).__name__}")
    CheckFormat(path, state.get("format"), state.get("schema_version"), format=NET_FORMAT,
                versions=NET_SCHEMA_VERSION)
    for key in ("dims", "config", "metadata", "state_dict"):
        if key not in state:
            raise ValueError(f"{path}: {key}: missing")
    try:
        net = MulsaNet(state["dims"], MulsaConfig.from_dict(state["config"], where=str(path)))
        net.load_state_dict(state["state_dict"])
    except (RuntimeError, TypeError, ValueError, KeyError) as e:
        raise ValueError(f"{path}: the weights do not fit the saved configuration: {e}") from None
    return net.eval(), state["metadata"]
