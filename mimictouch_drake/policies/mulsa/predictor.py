"""MulsaPredictor: a trained MULSA network with what it needs to act (the inputs' normalization,
the action range, the encoders' identity, the demonstrations' rate), and its file `mulsa.pt`.

The network outputs actions in the training set's min-max normalized units (`action_mse.py`);
`predict` turns them back into metres and radians: a = low + y * (high - low) (a component that
did not vary in the training set has high == low and is divided by 1 there, so it comes back as
low + y).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mimictouch_drake.learning.action_mse import ACTION_SIZE
from mimictouch_drake.policies.mulsa.inputs import MulsaInputs

if TYPE_CHECKING:
    from pydrake.math import RigidTransform

    from mimictouch_drake.learning.encoders import Encoders
    from mimictouch_drake.learning.mulsa import MulsaNet

MODEL_FILE = "mulsa.pt"


def action_span(low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """The per-component divisor of the min-max normalization (1 where high == low)."""
    return np.where(high > low, high - low, 1.0)


class MulsaPredictor:
    """A MULSA network that maps observations (y_T, y_A, X_WE) to 6D delta-pose actions."""

    def __init__(self, net: MulsaNet, *, inputs: MulsaInputs, action_low: np.ndarray,
                 action_high: np.ndarray, encoders_identity: str, rate_hz: float):
        low = np.asarray(action_low, dtype=np.float64)
        high = np.asarray(action_high, dtype=np.float64)
        if low.shape != (ACTION_SIZE,) or high.shape != (ACTION_SIZE,) or np.any(high < low) \
                or not np.all(np.isfinite(low)) or not np.all(np.isfinite(high)):
            raise ValueError(f"MulsaPredictor: action_low {low} and action_high {high}: expected "
                             "two finite 6-vectors with low <= high")
        if net.dims != inputs.dims:
            raise ValueError(f"MulsaPredictor: the network takes inputs of widths {net.dims}, the "
                             f"normalization gives {inputs.dims}")
        if not (np.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"MulsaPredictor: rate_hz: expected > 0 Hz, got {rate_hz!r}")
        self.net = net.eval()
        self.inputs = inputs
        self.action_low, self.action_high = low, high
        self.encoders_identity = str(encoders_identity)
        self.rate_hz = float(rate_hz)

    @property
    def dims(self) -> dict[str, int]:
        return self.inputs.dims

    def normalize_actions(self, actions: np.ndarray) -> np.ndarray:
        """(n, 6) actions in the training set's min-max units."""
        a = np.asarray(actions, dtype=np.float64)
        return (a - self.action_low) / action_span(self.action_low, self.action_high)

    def predict(self, y_T: np.ndarray, y_A: np.ndarray,
                X_WE: np.ndarray | RigidTransform) -> np.ndarray:
        """(n, 6) actions (m, rad) for n observations (`MulsaInputs.normalize` says the shapes)."""
        y = self.net.predict(self.inputs.normalize(y_T, y_A, X_WE))
        return self.action_low + y * action_span(self.action_low, self.action_high)

    def check_encoders(self, encoders: Encoders, where: str = "MULSA") -> None:
        """Raises ValueError naming both identities when `encoders` are not the ones trained on."""
        if encoders.identity != self.encoders_identity:
            raise ValueError(f"{where}: trained on the embeddings of encoders "
                             f"{self.encoders_identity!r}, but the given encoders are "
                             f"{encoders.identity!r}; train MULSA with them")
        for name, dim in (("tactile", encoders.tactile_dim), ("audio", encoders.audio_dim)):
            if dim != self.dims[name]:
                raise ValueError(f"{where}: takes {self.dims[name]}-d {name} embeddings, the "
                                 f"encoders give {dim}")

    def save(self, path: Path | str) -> Path:
        """Writes mulsa.pt (into `path` when it is a folder) atomically."""
        path = Path(path)
        path = path / MODEL_FILE if path.is_dir() or not path.suffix else path
        return self.net.save(path, {
            "inputs": self.inputs.to_dict(), "action_low": self.action_low.tolist(),
            "action_high": self.action_high.tolist(), "encoders_identity": self.encoders_identity,
            "rate_hz": self.rate_hz})

    @classmethod
    def load(cls, path: Path | str, encoders: Encoders | None = None) -> "MulsaPredictor":
        """Reads mulsa.pt (or a `train-mulsa` folder holding it); with `encoders`, also checks
        they are the ones it was trained with. ValueError naming the file otherwise."""
        from mimictouch_drake.learning.mulsa import load_mulsa_net

        path = Path(path)
        path = path / MODEL_FILE if path.is_dir() else path
        net, meta = load_mulsa_net(path)
        try:
            predictor = cls(net, inputs=MulsaInputs.from_dict(meta["inputs"]),
                            action_low=np.asarray(meta["action_low"]),
                            action_high=np.asarray(meta["action_high"]),
                            encoders_identity=meta["encoders_identity"], rate_hz=meta["rate_hz"])
        except KeyError as e:
            raise ValueError(f"{path}: metadata: {e.args[0]}: missing") from None
        except (TypeError, ValueError) as e:
            raise ValueError(f"{path}: metadata: {e}") from None
        if encoders is not None:
            predictor.check_encoders(encoders, where=str(path))
        return predictor
