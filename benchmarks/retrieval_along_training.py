"""Contact-phase retrieval of held-out demos along BYOL (touch) or BYOL-A (sound) training.

Trains one learner of the cpu profile (`learning/byol.py` or `learning/byol_a.py`, their own
augmentations) on the training demos, and every `--every` steps embeds the held-out demos with its
online encoder and retrieves each one's phases from the others (1-NN, L2, leave one demo out: the
retrieval of `eval/encoder_eval.py`, over every split instead of one). Before training it prints
the same for `random-cpu-0` as it is (raw log-mels) and for the raw features. One JSON line per
evaluation. `--neighbours N` makes the second view a sample up to N steps away in the same demo
(temporal positives); `--crop a` narrows BYOL-A's stretch range to (a, 1/a).
`--objective time-contrastive` (sound only) trains the same encoder with InfoNCE instead of
BYOL-A: the positive of a window is one up to `--neighbours` steps away in the same demo, the
batch's other windows are the negatives, each view circularly shifted in time by up to 3 frames
and offset by a random gain (`TimeContrastive`; docs/learning.md, session 14).

    python benchmarks/retrieval_along_training.py --train runs/representation.h5 \\
        --test runs/test.h5 --modality audio --steps 1500 --every 500
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import numpy as np
import torch
import torch.nn.functional as F

from mimictouch_drake.data.dataset import read_dataset
from mimictouch_drake.eval import encoder_eval as ee
from mimictouch_drake.learning.byol import BYOL, TactileAugment, to_float_images
from mimictouch_drake.learning.byol_a import BYOLA, AudioAugment
from mimictouch_drake.learning.encoders import Encoders, profile_named
from mimictouch_drake.learning.training import prepare_training_data


def LeaveOneDemoOut(x: np.ndarray, phase: np.ndarray, demo: np.ndarray) -> dict:
    """Accuracy and balanced accuracy of retrieving each demo's phases from the other demos."""
    predicted = np.empty_like(phase)
    for i in np.unique(demo):
        query = demo == i
        predicted[query] = ee.knn_predict(x[~query], phase[~query], x[query])
    scores = ee.retrieval_scores(predicted, phase)
    return {"accuracy": round(scores["accuracy"], 3),
            "balanced": round(scores["balanced_accuracy"], 3)}


class TimeContrastive:
    """InfoNCE on an encoder's features through a 2-layer projection head (temperature `tau`)."""

    def __init__(self, encoder: torch.nn.Module, feature_dim: int, *, tau: float = 0.1,
                 lr: float = 3e-4, seed: int = 0):
        self.encoder, self.tau = encoder, tau
        self.head = torch.nn.Sequential(torch.nn.Linear(feature_dim, 512), torch.nn.ReLU(),
                                        torch.nn.Linear(512, 128))
        self.optimizer = torch.optim.Adam(list(encoder.parameters())
                                          + list(self.head.parameters()), lr=lr)
        self.rng = np.random.default_rng(seed)

    def view(self, log_mels: torch.Tensor) -> torch.Tensor:
        shifts = self.rng.integers(-3, 4, len(log_mels))
        x = torch.stack([torch.roll(v, int(k), dims=-1) for v, k in zip(log_mels, shifts)])
        gain = self.rng.normal(0.0, 0.1, (len(x), 1, 1, 1)).astype(np.float32)
        return x + torch.from_numpy(gain)

    def step(self, first: torch.Tensor, second: torch.Tensor) -> float:
        self.encoder.train()
        z1 = F.normalize(self.head(self.encoder(self.view(first))), dim=1)
        z2 = F.normalize(self.head(self.encoder(self.view(second))), dim=1)
        logits = z1 @ z2.T / self.tau
        labels = torch.arange(len(z1))
        loss = 0.5 * (F.cross_entropy(logits, labels) + F.cross_entropy(logits.T, labels))
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()
        return loss.item()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--train", required=True, help="dataset the learner trains on")
    parser.add_argument("--test", required=True, help="held-out simulated human demos")
    parser.add_argument("--modality", choices=("tactile", "audio"), required=True)
    parser.add_argument("--steps", type=int, default=600)
    parser.add_argument("--every", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--neighbours", type=int, default=0)
    parser.add_argument("--crop", type=float, default=None)
    parser.add_argument("--objective", choices=("byol", "time-contrastive"), default="byol")
    parser.add_argument("--batch", type=int, default=None, help="default: the profile's")
    args = parser.parse_args()
    if args.objective == "time-contrastive" and args.modality != "audio":
        parser.error("--objective time-contrastive: sound only (--modality audio)")
    torch.set_num_threads(1)
    profile = profile_named("cpu")
    train = read_dataset(args.train, load_raw=False)
    data = prepare_training_data(train, profile, where=args.train)
    owner = np.concatenate([np.full(len(t), i) for i, t in enumerate(train)])
    test = read_dataset(args.test, load_raw=False)
    keep = ee.labelled_indices(test, args.test)
    phase = np.concatenate([t.phase[k] for t, k in zip(test, keep)]).astype(np.int64)
    demo = np.concatenate([np.full(len(k), i) for i, k in enumerate(keep)])
    inputs = np.concatenate([(t.tactile if args.modality == "tactile" else t.audio)[k]
                             for t, k in zip(test, keep)])

    tactile_cfg = dataclasses.replace(profile.tactile, seed=args.seed)
    audio_cfg = dataclasses.replace(profile.audio, seed=args.seed)
    if args.crop is not None:
        audio_cfg = dataclasses.replace(audio_cfg, freq_scale=(args.crop, 1 / args.crop),
                                        time_scale=(args.crop, 1 / args.crop))
    torch.manual_seed(args.seed)
    tactile, audio = BYOL(tactile_cfg), BYOLA(audio_cfg)
    learner = tactile if args.modality == "tactile" else audio
    optimizer = learner.make_optimizer()
    augment = TactileAugment(tactile_cfg) if args.modality == "tactile" else AudioAugment(audio_cfg)
    contrastive = (TimeContrastive(audio.online_encoder, audio_cfg.feature_dim, seed=args.seed)
                   if args.objective == "time-contrastive" else None)
    batch = args.batch or profile.batch_size

    def embed(encoders: Encoders) -> np.ndarray:
        return encoders.embed_tactile(inputs) if args.modality == "tactile" \
            else encoders.embed_audio(inputs)

    raw = ee.raw_tactile_features(inputs) if args.modality == "tactile" \
        else ee.raw_audio_features(inputs)
    print(json.dumps({"raw": LeaveOneDemoOut(raw, phase, demo),
                      "random-cpu-0": LeaveOneDemoOut(embed(Encoders.random("cpu", 0)), phase,
                                                      demo)}), flush=True)
    rng = np.random.default_rng(args.seed)
    losses, start = [], time.perf_counter()
    for step in range(args.steps + 1):
        if step % args.every == 0 or step == args.steps:
            encoders = Encoders.from_models("cpu", tactile, audio, data.audio_stats, identity="")
            print(json.dumps({"step": step, **LeaveOneDemoOut(embed(encoders), phase, demo),
                              "loss": round(float(np.mean(losses[-args.every:])), 3)
                              if losses else None,
                              "minutes": round((time.perf_counter() - start) / 60, 1)}),
                  flush=True)
        if step == args.steps:
            break
        index = np.sort(rng.choice(len(data), batch, replace=False))
        other = np.clip(index + rng.integers(-args.neighbours, args.neighbours + 1, len(index)),
                        0, len(data) - 1)
        other = np.where(owner[other] == owner[index], other, index)  # never across demos
        if contrastive is not None:
            losses.append(contrastive.step(torch.from_numpy(data.log_mels[index])[:, None],
                                           torch.from_numpy(data.log_mels[other])[:, None]))
            continue
        if args.modality == "tactile":
            view1 = augment(to_float_images(data.images[index]), view=0)
            view2 = augment(to_float_images(data.images[other]), view=1)
        else:
            first = torch.from_numpy(data.log_mels[index])[:, None]
            view1 = augment.view(first)
            view2 = augment.view(torch.from_numpy(data.log_mels[other])[:, None])
            augment.mixup.remember(first)
        losses.append(learner.step(view1, view2, optimizer))


if __name__ == "__main__":
    main()
