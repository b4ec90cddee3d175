"""MulsaConfig: the MULSA network's and its training's settings (no torch, so that the command
line can show the defaults without importing it; the network is in `mulsa.py`)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass


@dataclass(frozen=True)
class MulsaConfig:
    """The network and its training (see the module docstring: the defaults are ours)."""

    d_model: int = 64  # width of each modality's token
    heads: int = 4  # attention heads (d_model must divide by it)
    head_hidden: tuple[int, ...] = (256, 256)  # hidden widths of the MLP head
    dropout: float = 0.1  # in the attention and the head, during training
    learning_rate: float = 1e-3  # AdamW
    weight_decay: float = 1e-4  # AdamW
    batch_size: int = 64
    epochs: int = 150  # default total epochs of `train_mulsa`

    def __post_init__(self):
        for name in ("d_model", "heads", "batch_size", "epochs"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"MulsaConfig.{name}: expected an integer >= 1, got {v!r}")
        if self.d_model % self.heads:
            raise ValueError(f"MulsaConfig.heads: d_model {self.d_model} must be a multiple of "
                             f"heads, got {self.heads}")
        hidden = tuple(self.head_hidden)
        if not all(isinstance(h, int) and not isinstance(h, bool) and h >= 1 for h in hidden):
            raise ValueError(f"MulsaConfig.head_hidden: expected integers >= 1, got {hidden!r}")
        object.__setattr__(self, "head_hidden", hidden)
        if not (math.isfinite(self.dropout) and 0.0 <= self.dropout < 1.0):
            raise ValueError(f"MulsaConfig.dropout: expected 0 <= dropout < 1, got {self.dropout!r}")
        for name in ("learning_rate", "weight_decay"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0) or (name == "learning_rate" and v == 0):
                raise ValueError(f"MulsaConfig.{name}: expected a finite value "
                                 f"{'> 0' if name == 'learning_rate' else '>= 0'}, got {v!r}")

    def asdict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v
                for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict, where: str = "config") -> "MulsaConfig":
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"{where}: unknown MULSA settings {unknown}; expected {sorted(known)}")
        values = dict(data)
        if "head_hidden" in values:
            values["head_hidden"] = tuple(values["head_hidden"])
        return cls(**values)
