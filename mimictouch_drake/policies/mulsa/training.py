"""TrainMulsa: MULSA trained on a demonstration dataset's successful trajectories, on the same
inputs as the kNN library built from them with the same encoders.

The trajectories are embedded once with the frozen encoders into a `DemoLibrary` (exactly as
`build-library` makes one, k = 1: no k to choose), whose normalized keys and actions are MULSA's
training samples (`inputs.py`); `TrainMulsaOnLibrary` takes a library already built (the kNN's own
file) without embedding again. Only the transformer trains (`learning/mulsa_training.py`). After
every epoch `mulsa.pt` in the output folder holds the network so far with its normalization
(`predictor.py`), beside the training's checkpoint.pt, config.json and training_curve.png.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from mimictouch_drake.learning.mulsa_config import MulsaConfig
from mimictouch_drake.policies.mulsa.inputs import MulsaInputs
from mimictouch_drake.policies.mulsa.predictor import MODEL_FILE, MulsaPredictor

if TYPE_CHECKING:
    from mimictouch_drake.data.trajectory import Trajectory
    from mimictouch_drake.learning.encoders import Encoders
    from mimictouch_drake.learning.mulsa_training import MulsaData, MulsaTrainingReport
    from mimictouch_drake.policies.knn.library import DemoLibrary


def MulsaTrainingData(library: DemoLibrary) -> tuple[MulsaData, MulsaInputs]:
    """MULSA's training samples from a library's keys and actions, and their normalization."""
    from mimictouch_drake.learning.mulsa_training import MulsaData
    from mimictouch_drake.policies.knn.keys import MODALITIES
    from mimictouch_drake.policies.mulsa.predictor import action_span

    low, high = library.action_low, library.action_high
    targets = (library.actions - low) / action_span(low, high)
    data = MulsaData({m: library.normalized_keys(m) for m in MODALITIES}, targets)
    return data, MulsaInputs.from_library(library)


def TrainMulsaOnLibrary(library: DemoLibrary, out_dir: Path | str, *,
                        config: MulsaConfig = MulsaConfig(), epochs: int | None = None,
                        device: str = "cpu", seed: int = 0, threads: int = 1,
                        progress: bool = True) -> tuple[MulsaPredictor, MulsaTrainingReport]:
    """Trains MULSA on a kNN library's keys and actions (its own weights and k do not matter)
    into `out_dir`, resuming a run found there; returns the predictor and the training report.
    `threads` is torch's while training (`train_mulsa`)."""
    from mimictouch_drake.learning.mulsa_training import train_mulsa

    data, inputs = MulsaTrainingData(library)
    out = Path(out_dir)

    def predictor(net) -> MulsaPredictor:
        return MulsaPredictor(net, inputs=inputs, action_low=library.action_low,
                              action_high=library.action_high,
                              encoders_identity=library.encoders_identity,
                              rate_hz=library.rate_hz)

    net, report = train_mulsa(
        data, out, config, epochs=epochs, device=device, seed=seed, threads=threads,
        progress=progress, on_epoch=lambda net: predictor(net).save(out / MODEL_FILE),
        identity={"encoders_identity": library.encoders_identity, "rate_hz": library.rate_hz,
                  "action_low": library.action_low.tolist(),
                  "action_high": library.action_high.tolist(),
                  "trajectories": library.num_trajectories})
    if report.resumed_from >= report.epochs and not (out / MODEL_FILE).exists():
        predictor(net).save(out / MODEL_FILE)  # finished before, its model file since removed
    return predictor(net), report


def TrainMulsa(trajectories: Sequence[Trajectory], encoders: Encoders, out_dir: Path | str, *,
               config: MulsaConfig = MulsaConfig(), epochs: int | None = None,
               trajectory_ids: Sequence[int] | None = None, rate_hz: float | None = None,
               device: str = "cpu", seed: int = 0, threads: int = 1,
               progress: bool = True) -> tuple[MulsaPredictor, MulsaTrainingReport]:
    """Trains MULSA on `trajectories` embedded with `encoders` (see the module docstring; the
    library of `DemoLibrary.build` with `trajectory_ids` and `rate_hz`, then
    `TrainMulsaOnLibrary`)."""
    from mimictouch_drake.policies.knn.library import DemoLibrary

    library = DemoLibrary.build(trajectories, encoders, k=1, trajectory_ids=trajectory_ids,
                                rate_hz=rate_hz, progress=progress)
    return TrainMulsaOnLibrary(library, out_dir, config=config, epochs=epochs, device=device,
                               seed=seed, threads=threads, progress=progress)
