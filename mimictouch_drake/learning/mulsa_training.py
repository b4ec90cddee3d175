"""Training MULSA's network (`mulsa.py`) on precomputed inputs, resumably.

`train_mulsa(data, out_dir)` trains a `MulsaNet` on `MulsaData`: each sample's inputs (the frozen
encoders' embeddings and the pose features, as the kNN library keys them) and its action in the
training set's min-max normalized units. The loss is the paper's action MSE (`action_mse.py`:
squared errors summed over the 6 normalized components, averaged over samples), so the loss curve
reads in the units of the offline MSE. After every epoch it writes into `out_dir`, atomically:

    checkpoint.pt        everything needed to continue: the network, the AdamW state, the loss
                         history, the number of finished epochs (format, schema version)
    config.json          the configuration (network and training settings, input widths, the
                         sample count and a hash of the training data, the seed)
    training_curve.png   the loss per step and per epoch (every CURVE_EVERY epochs and the last)

and calls `on_epoch(net)` (the policy side writes its inference file there). Running it again on
the same `out_dir` continues after the last finished epoch; the saved configuration must match
(apart from the number of epochs) and a corrupt checkpoint is an error naming the file. Epoch e
shuffles with the seed (seed, e) and draws dropout from seed * 100,003 + e, so a resumed run
repeats the epochs a run without interruption would have made.

torch only; no Drake imports.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from mimictouch_drake.files import (CheckFormat, ConfigDifferences, SaveTorchAtomically,
                                    WriteAtomically)
from mimictouch_drake.learning.byol import resolve_device
from mimictouch_drake.learning.mulsa import ACTION_SIZE, INPUTS, MulsaNet
from mimictouch_drake.learning.mulsa_config import MulsaConfig

CHECKPOINT_FILE, CONFIG_FILE, CURVE_FILE = "checkpoint.pt", "config.json", "training_curve.png"
CHECKPOINT_FORMAT = "mimictouch_drake.mulsa_training"
CHECKPOINT_SCHEMA_VERSION = 1
CURVE_EVERY = 10  # epochs between redrawings of the curve (about 0.1 s each); and the last


class MulsaCheckpointError(ValueError):
    """A MULSA training checkpoint is corrupt or belongs to another run; names the file."""


@dataclass
class MulsaData:
    """Training samples: {input: (N, dim)} arrays in `mulsa.INPUTS` and (N, 6) normalized
    actions."""

    inputs: dict[str, np.ndarray]
    targets: np.ndarray

    def __post_init__(self):
        missing = [m for m in INPUTS if m not in self.inputs]
        if missing:
            raise ValueError(f"MulsaData.inputs: missing {missing}; expected {list(INPUTS)}")
        self.targets = np.ascontiguousarray(self.targets, dtype=np.float32)
        N = len(self.targets)
        if self.targets.shape != (N, ACTION_SIZE) or N == 0 or not np.isfinite(self.targets).all():
            raise ValueError(f"MulsaData.targets: expected finite (N >= 1, {ACTION_SIZE}) actions, "
                             f"got shape {self.targets.shape}")
        inputs = {}
        for m in INPUTS:
            x = np.array(self.inputs[m], dtype=np.float32)  # a copy: torch shares it
            if x.ndim != 2 or len(x) != N or x.shape[1] < 1 or not np.isfinite(x).all():
                raise ValueError(f"MulsaData.inputs[{m!r}]: expected finite ({N}, dim) values for "
                                 f"the {N} actions, got shape {x.shape}")
            inputs[m] = x
        self.inputs = inputs

    def __len__(self) -> int:
        return len(self.targets)

    @property
    def dims(self) -> dict[str, int]:
        return {m: self.inputs[m].shape[1] for m in INPUTS}

    def sha256(self) -> str:
        """A hash of every input and target: a resumed run must train on the same samples."""
        h = hashlib.sha256()
        for a in [self.inputs[m] for m in INPUTS] + [self.targets]:
            h.update(str(a.shape).encode())
            h.update(a.tobytes())
        return h.hexdigest()


@dataclass
class MulsaTrainingReport:
    epochs: int  # finished epochs in out_dir now
    resumed_from: int  # finished epochs found in out_dir at the start (0: a fresh run)
    loss: float  # mean training loss of the last epoch (dropout on)
    first_loss: float  # mean training loss of the first epoch
    samples: int  # training samples per epoch
    samples_per_s: float  # of this run's training
    wall_time_s: float  # this run
    out_dir: str
    history: list = field(default_factory=list)  # per epoch: {"epoch", "loss"}

    def asdict(self) -> dict:
        return dataclasses.asdict(self)


def _json_ready(value: object) -> object:
    return json.loads(json.dumps(value))  # tuples -> lists, as they come back from a file


def load_mulsa_checkpoint(path: Path) -> dict:
    """Reads and checks a training checkpoint; MulsaCheckpointError names the file."""
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises several types for a truncated or foreign file
        raise MulsaCheckpointError(f"{path}: not a readable training checkpoint (truncated or "
                                   f"corrupt?): {type(e).__name__}: {e}; delete it to start "
                                   "again") from None
    if not isinstance(state, dict):
        raise MulsaCheckpointError(f"{path}: expected a MULSA training checkpoint")
    CheckFormat(path, state.get("format"), state.get("schema_version"), format=CHECKPOINT_FORMAT,
                versions=CHECKPOINT_SCHEMA_VERSION, error=MulsaCheckpointError)
    for key in ("config", "epoch", "model", "optimizer", "history", "step_losses"):
        if key not in state:
            raise MulsaCheckpointError(f"{path}: {key}: missing")
    return state


def _check_config(path: Path, saved: dict, wanted: dict) -> None:
    diffs = ConfigDifferences(saved, wanted)
    if diffs:
        raise MulsaCheckpointError(f"{path}: the run in this folder has another configuration ("
                                   + "; ".join(diffs[:4]) + "); use another --out, or the same "
                                   "settings and demonstrations to resume")


def _write_curve(path: Path, step_losses: list, history: list) -> None:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 3.5))
    ax = fig.subplots()
    ax.plot(np.arange(1, len(step_losses) + 1), step_losses, lw=0.8, alpha=0.6, label="step")
    if history:
        per_epoch = len(step_losses) / len(history)
        ax.plot([per_epoch * h["epoch"] for h in history], [h["loss"] for h in history], "o-",
                ms=2, label="epoch mean")
    ax.set_yscale("log")
    ax.set_title("MULSA behaviour cloning")
    ax.set_xlabel("step")
    ax.set_ylabel("MSE (normalized 6D action)")
    ax.legend()
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100)
    WriteAtomically(path, buffer.getvalue())


def train_mulsa(data: MulsaData, out_dir: Path | str, config: MulsaConfig = MulsaConfig(), *,
                epochs: int | None = None, device: str = "cpu", seed: int = 0,
                threads: int = 1, progress: bool = True,
                on_epoch: Callable[[MulsaNet], None] | None = None,
                identity: dict | None = None) -> tuple[MulsaNet, MulsaTrainingReport]:
    """Trains a MulsaNet (see the module docstring); returns it (in eval mode) and the report.

    `epochs` is the total wanted in `out_dir` (default `config.epochs`); a run that finds that
    many finished already trains nothing. `identity` (plain values, e.g. the encoders' identity)
    joins the configuration that a resumed run must match. `threads` is torch's CPU threads while
    training (restored after): the network is small, so one is fastest; with two on a 2-core
    machine whose cores were busy a step took 190 ms instead of 5."""
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise ValueError(f"threads: expected an integer >= 1, got {threads!r}")
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        return _train(data, Path(out_dir), config, epochs=epochs, device=device, seed=seed,
                      progress=progress, on_epoch=on_epoch, identity=identity)
    finally:
        torch.set_num_threads(previous)


def _train(data, out_dir, config, *, epochs, device, seed, progress, on_epoch, identity):
    from tqdm import tqdm

    start_wall = time.perf_counter()
    epochs = config.epochs if epochs is None else int(epochs)
    if epochs < 1:
        raise ValueError(f"epochs: expected >= 1, got {epochs}")
    out = Path(out_dir)
    dev = resolve_device(device)
    settings = config.asdict()
    settings.pop("epochs")  # the total may grow on a resumed run
    run_config = {"model": settings, "dims": data.dims, "samples": len(data),
                  "data_sha256": data.sha256(), "seed": int(seed), **(identity or {})}
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        net = MulsaNet(data.dims, config)
    net.set_input_statistics(data.inputs)
    net.to(dev)
    optimizer = torch.optim.AdamW(net.parameters(), lr=config.learning_rate,
                                  weight_decay=config.weight_decay)
    history: list = []
    step_losses: list = []
    checkpoint_path = out / CHECKPOINT_FILE
    resumed_from = 0
    if checkpoint_path.exists():
        state = load_mulsa_checkpoint(checkpoint_path)
        _check_config(checkpoint_path, state["config"], run_config)
        try:
            net.load_state_dict(state["model"])
            optimizer.load_state_dict(state["optimizer"])
        except (RuntimeError, ValueError, KeyError, TypeError) as e:
            raise MulsaCheckpointError(f"{checkpoint_path}: does not fit the configuration: "
                                       f"{e}") from None
        resumed_from = int(state["epoch"])
        history, step_losses = list(state["history"]), list(state["step_losses"])
    WriteAtomically(out / CONFIG_FILE, (json.dumps(_json_ready(run_config), indent=2)
                                        + "\n").encode())

    n = len(data)
    inputs = {m: torch.from_numpy(data.inputs[m]).to(dev) for m in INPUTS}
    targets = torch.from_numpy(data.targets).to(dev)
    batch = min(config.batch_size, n)
    trained, train_time = 0, 0.0
    bar = tqdm(range(resumed_from, epochs), desc="epochs", unit="epoch", disable=not progress,
               initial=resumed_from, total=epochs)
    with torch.random.fork_rng(devices=[dev] if dev.type == "cuda" else []):
        for epoch in bar:
            t0 = time.perf_counter()
            torch.manual_seed(seed * 100_003 + epoch)  # dropout: a resumed epoch repeats exactly
            order = torch.from_numpy(np.random.default_rng([seed, epoch]).permutation(n)).to(dev)
            net.train()
            losses, total = [], 0.0
            for start in range(0, n, batch):
                index = order[start:start + batch]
                predicted = net({m: inputs[m][index] for m in INPUTS})
                loss = ((predicted - targets[index]) ** 2).sum(dim=1).mean()
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
                value = loss.item()
                losses.append(value)
                total += value * len(index)
            trained += n
            train_time += time.perf_counter() - t0
            step_losses += losses
            history.append({"epoch": epoch + 1, "loss": total / n})
            bar.set_postfix(loss=f"{history[-1]['loss']:.4f}")
            net.eval()
            SaveTorchAtomically(checkpoint_path, {
                "format": CHECKPOINT_FORMAT, "schema_version": CHECKPOINT_SCHEMA_VERSION,
                "config": _json_ready(run_config), "epoch": epoch + 1,
                "model": {k: v.detach().cpu() for k, v in net.state_dict().items()},
                "optimizer": optimizer.state_dict(), "history": history,
                "step_losses": step_losses})
            if on_epoch is not None:
                on_epoch(net)
            if (epoch + 1) % CURVE_EVERY == 0 or epoch + 1 == epochs:
                _write_curve(out / CURVE_FILE, step_losses, history)
    net.eval()
    nan = float("nan")
    return net, MulsaTrainingReport(
        epochs=len(history), resumed_from=resumed_from,
        loss=history[-1]["loss"] if history else nan,
        first_loss=history[0]["loss"] if history else nan, samples=n,
        samples_per_s=trained / train_time if train_time > 0 else 0.0,
        wall_time_s=time.perf_counter() - start_wall, out_dir=str(out), history=history)
