"""Hand-written residuals on top of the kNN policy: is there a correction, inside the residual's
own policy class and limits, that beats the kNN alone? (docs/residual.md, session 15)

Each residual is a proportional law built exactly into a `ResidualActor`'s weights (a ReLU MLP
passes a linear map through as pairs relu(z) - relu(-z); the output is tanh of it, as every
actor's), saved as a residual.pt and evaluated with the ordinary `Evaluate` on the given seeds,
so the figures are the same rollouts `mimictouch evaluate --policy residual` runs:

  zero        the zero residual (the kNN itself, through the residual path)
  push K      a constant downward residual u_z = -K (K < 1, of the 1.5 mm limit) every step
  damp K      rotation residual -K * E's tilt from the library's reference rotation
  hold K      damp, and the kNN's own rotation cancelled (up to the limit)

Prints one JSON line per residual (successes, the failure reasons). Observation: the library's
normalization (the full embeddings).

    python benchmarks/handmade_residuals.py --library runs/lib12/library.npz \\
        --encoders random-cpu-0 --residual push 0.9 --seed 100000 --n 25 --out probe/
"""

from __future__ import annotations

import argparse
import json
import logging
from collections import Counter
from pathlib import Path

import numpy as np
import torch

from mimictouch_drake import INSERTION_SCENARIOS
from mimictouch_drake.eval.rollouts import Evaluate
from mimictouch_drake.policies.factory import LoadEncoders, PolicySpec
from mimictouch_drake.policies.knn.library import DemoLibrary
from mimictouch_drake.policies.residual.actor import RESIDUAL_LIMITS, ResidualActor
from mimictouch_drake.policies.residual.file import FileSha256, SaveResidual
from mimictouch_drake.actions import ACTION_SIZE
from mimictouch_drake.policies.residual.observation import (ACTION_SCALE, POSE_SIZE,
                                                             ObservationNormalizer)
from mimictouch_drake.scenario import LoadScenario

KINDS = ("zero", "push", "damp", "hold")


def LinearActor(W: np.ndarray, b: np.ndarray) -> ResidualActor:
    """A ResidualActor whose output is exactly tanh(W obs + b)."""
    n_out, n_in = W.shape
    actor = ResidualActor(obs_size=n_in, hidden=(2 * n_out, 2 * n_out))
    f32 = lambda x: torch.as_tensor(np.asarray(x), dtype=torch.float32)  # noqa: E731
    with torch.no_grad():
        first, second = actor.latent_pi[0], actor.latent_pi[2]
        first.weight.copy_(f32(np.vstack([W, -W])))
        first.bias.copy_(f32(np.concatenate([b, -b])))
        second.weight.copy_(torch.eye(2 * n_out))
        second.bias.zero_()
        actor.mu.weight.copy_(f32(np.hstack([np.eye(n_out), -np.eye(n_out)])))
        actor.mu.bias.zero_()
    return actor.eval()


def HandmadeLaw(kind: str, gain: float, normalizer: ObservationNormalizer) -> tuple:
    """(W, b) of the residual `kind` over `normalizer`'s observation."""
    if kind not in KINDS:
        raise ValueError(f"residual: expected one of {KINDS}, got {kind!r}")
    W, b = np.zeros((6, normalizer.size)), np.zeros(6)
    if kind == "push":
        if not 0 <= gain < 1:
            raise ValueError(f"push: K must be in [0, 1) (tanh never reaches 1), got {gain}")
        b[2] = np.arctanh(-gain)
    elif kind in ("damp", "hold"):
        # [embeddings (full or whitened), pose (6), a_o (6), a_prev (6)]: where the pose starts
        pose = normalizer.size - POSE_SIZE - 2 * ACTION_SIZE
        a_o = pose + 6
        # The raw tilt is obs * divisor + centre; its world rotation vector R_ref t (small angles).
        M = normalizer.R_ref @ np.diag(normalizer.pose_divisor[3:])
        c = normalizer.R_ref @ normalizer.pose_center[3:]
        for i in range(3):
            limit = RESIDUAL_LIMITS[3 + i]
            W[3 + i, pose + 3:pose + 6] = -gain * M[i] / limit
            b[3 + i] = -gain * c[i] / limit
            if kind == "hold":
                W[3 + i, a_o + 3 + i] = -ACTION_SCALE[3 + i] / limit
    return W, b


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--library", required=True)
    parser.add_argument("--encoders", required=True)
    parser.add_argument("--scenario_name", default="Default")
    parser.add_argument("--residual", nargs=2, action="append", metavar=("KIND", "K"),
                        required=True, help=f"one of {KINDS} and its gain (repeatable)")
    parser.add_argument("--seed", type=int, default=100_000)
    parser.add_argument("--n", type=int, default=25)
    parser.add_argument("--processes", type=int, default=2)
    parser.add_argument("--out", required=True, help="folder for the residual files and CSVs")
    args = parser.parse_args()
    logging.getLogger("drake").setLevel(logging.ERROR)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    encoders = LoadEncoders(args.encoders)
    normalizer = ObservationNormalizer.from_library(DemoLibrary.load(args.library))
    scenario = LoadScenario(filename=INSERTION_SCENARIOS, scenario_name=args.scenario_name)
    for kind, gain in args.residual:
        W, b = HandmadeLaw(kind, float(gain), normalizer)
        path = out / f"residual_{kind}_{gain}.pt"
        SaveResidual(path, LinearActor(W, b), normalizer, base="knn",
                     encoders_identity=encoders.identity, library_sha256=FileSha256(args.library),
                     scenario_name=args.scenario_name)
        spec = PolicySpec("residual", library=args.library, encoders=args.encoders,
                          residual=str(path))
        e = Evaluate(scenario, spec, n=args.n, seed=args.seed, processes=args.processes,
                     progress=False, csv_path=out / f"{kind}_{gain}_{args.seed}.csv")
        print(json.dumps({"residual": kind, "K": float(gain), "seeds": [args.seed,
                          args.seed + args.n - 1], "successes": e.successes, "n": e.n,
                          "reasons": Counter(o.reason for o in e.outcomes)}), flush=True)


if __name__ == "__main__":
    main()
