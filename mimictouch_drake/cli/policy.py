"""`mimictouch build-library`, `mimictouch train-mulsa` and `mimictouch offline-eval`: the kNN
demonstration library (policies/knn/), the MULSA baseline trained on the same demos and inputs
(policies/mulsa/), and their offline MSE on one noisy copy of a test set (eval/offline.py)."""

from __future__ import annotations

import argparse

from mimictouch_drake.cli.common import ENCODERS_HELP, add_json_argument, print_json


def _numbers(kind, text: str, what: str) -> list:
    try:
        values = [kind(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what}: expected comma-separated numbers, got {text!r}")
    if not values:
        raise argparse.ArgumentTypeError(f"{what}: expected at least one number, got {text!r}")
    return values


def _k_list(text: str) -> list[int]:
    return _numbers(int, text, "--k")


def _weights(text: str) -> list[float]:
    values = _numbers(float, text, "--weights")
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"--weights: expected three numbers (tactile, audio, pose), "
                                         f"got {text!r}")
    return values


def _build_library(args) -> int:
    from mimictouch_drake.data.dataset import read_successful
    from mimictouch_drake.policies.factory import LoadEncoders
    from mimictouch_drake.policies.knn.library import DemoLibrary

    ids, trajectories, total = read_successful(args.dataset)
    encoders = LoadEncoders(args.encoders)
    library = DemoLibrary.build(trajectories, encoders, k=args.k, weights=args.weights,
                                trajectory_ids=ids, rate_hz=args.rate, progress=True,
                                search=args.search)
    library.save(args.out)
    report = {"keys": len(library), "trajectories": library.num_trajectories, "k": library.k,
              "rate_hz": library.rate_hz,
              "validation_mse": {str(k): v for k, v in library.validation_mse.items()},
              "weights": library.weights.tolist(), "encoders": library.encoders_identity,
              "dims": library.dims, "out": str(args.out)}
    mse = ", ".join(f"k={k}: {v:.3f}" for k, v in library.validation_mse.items())
    print(f"library of {report['keys']} keys from {report['trajectories']} successful trajectories "
          f"(of {total}) in {args.dataset}; k = {library.k}"
          + (f" by leave-one-trajectory-out MSE ({mse})" if mse else "")
          + f"; written to {args.out}")
    print_json(args, report)
    return 0


def _train_mulsa(args) -> int:
    from mimictouch_drake.data.dataset import read_successful
    from mimictouch_drake.learning.mulsa_config import MulsaConfig
    from mimictouch_drake.policies.factory import LoadEncoders
    from mimictouch_drake.policies.mulsa.training import TrainMulsa

    config = MulsaConfig(d_model=args.d_model, heads=args.heads, dropout=args.dropout,
                         learning_rate=args.learning_rate, batch_size=args.batch_size)
    options = {"config": config, "epochs": args.epochs, "device": args.device,
               "seed": args.seed, "threads": args.threads}
    if args.library:
        from mimictouch_drake.policies.knn.library import DemoLibrary
        from mimictouch_drake.policies.mulsa.training import TrainMulsaOnLibrary

        library = DemoLibrary.load(args.library, encoders=LoadEncoders(args.encoders)
                                   if args.encoders else None)
        _, report = TrainMulsaOnLibrary(library, args.out, **options)
        identity, source = library.encoders_identity, f"the library {args.library}"
        trajectories = library.num_trajectories
    else:
        if not args.encoders:
            raise ValueError("train-mulsa: --dataset needs the encoders to embed it (--encoders)")
        ids, good, total = read_successful(args.dataset)
        encoders = LoadEncoders(args.encoders)
        _, report = TrainMulsa(good, encoders, args.out, trajectory_ids=ids, rate_hz=args.rate,
                               **options)
        identity, trajectories = encoders.identity, len(good)
        source = f"{len(good)} successful trajectories (of {total}) in {args.dataset}"
    if report.resumed_from and report.resumed_from >= report.epochs:
        print(f"{args.out}: already trained for {report.epochs} epoch(s); nothing to do "
              "(give a larger --epochs to continue)")
    elif report.resumed_from:
        print(f"resumed {args.out} after epoch {report.resumed_from}")
    print(f"MULSA on {report.samples} samples of {source}, encoders {identity}: "
          f"{report.epochs} epoch(s), "
          f"training MSE {report.first_loss:.4f} (epoch 1) -> {report.loss:.4f}; "
          f"{report.wall_time_s:.1f} s wall; written to {args.out} (mulsa.pt, checkpoint.pt, "
          "config.json, training_curve.png)")
    r = report.asdict()
    print_json(args, {"epochs": r["epochs"], "resumed_from": r["resumed_from"],
                      "first_loss": r["first_loss"], "final_loss": r["loss"],
                      "samples": r["samples"], "trajectories": trajectories,
                      "samples_per_s": r["samples_per_s"], "wall_time_s": r["wall_time_s"],
                      "encoders": identity, "out_dir": r["out_dir"],
                      "history": r["history"]})
    return 0


def _offline_eval(args) -> int:
    from mimictouch_drake.data.dataset import read_successful
    from mimictouch_drake.eval.offline import (ABLATION_WEIGHTS, ConstantAction, OfflineNoise,
                                               offline_mse)
    from mimictouch_drake.policies.factory import LoadEncoders
    from mimictouch_drake.policies.knn.library import DemoLibrary

    library = DemoLibrary.load(args.library)
    spec = args.encoders
    if spec is None:
        if not library.encoders_identity.startswith("random-"):
            raise ValueError(f"{args.library} was built with the encoders {library.encoders_identity!r}; "
                             "give their checkpoint directory with --encoders")
        spec = library.encoders_identity
    encoders = LoadEncoders(spec)
    _, trajectories, total = read_successful(args.test)
    weights = {"library": library.weights}
    if args.ablation:
        weights.update(ABLATION_WEIGHTS)
    noise = OfflineNoise(position=args.position_noise, tactile_sigma=args.tactile_sigma,
                         audio_sigma=args.audio_sigma)
    others = {"mean action": ConstantAction(library.actions.mean(axis=0))}
    if args.mulsa:
        from mimictouch_drake.policies.mulsa.predictor import MulsaPredictor

        others["mulsa"] = MulsaPredictor.load(args.mulsa, encoders=encoders)
    mse = offline_mse(library, trajectories, encoders, weights=weights, others=others,
                      seed=args.seed, noise=noise, progress=True)
    report = {"mse": mse["library"], "test_trajectories": len(trajectories),
              "actions": sum(len(t) - 1 for t in trajectories), "k": library.k, "seed": args.seed,
              "mean_action_mse": mse["mean action"]}
    print(f"offline MSE {report['mse']:.3f} over {report['actions']} actions of "
          f"{len(trajectories)} successful test trajectories (of {total}) with the paper's noise, "
          f"seed {args.seed}")
    if args.mulsa:
        report["mulsa_mse"] = mse["mulsa"]
        print(f"MULSA ({args.mulsa}) on the same noisy observations: {mse['mulsa']:.3f}")
    print(f"always the library's mean action: {mse['mean action']:.3f}")
    if args.ablation:
        report["ablation"] = {name: mse[name] for name in ABLATION_WEIGHTS}
        print("ablation: " + ", ".join(f"{name} {v:.3f}" for name, v in report["ablation"].items()))
    print_json(args, report)
    return 0


def add_commands(commands: argparse._SubParsersAction) -> None:
    from mimictouch_drake.policies.knn.library import DEFAULT_K_CHOICES, SEARCH_METHODS

    lib = commands.add_parser(
        "build-library", help="the kNN demonstration library from a dataset's successful "
                              "trajectories and the encoders")
    lib.add_argument("--dataset", required=True, help="dataset file (.h5)")
    lib.add_argument("--encoders", required=True, help=ENCODERS_HELP)
    lib.add_argument("--out", required=True, help="library file to write (.npz)")
    lib.add_argument("--k", type=_k_list, default=list(DEFAULT_K_CHOICES),
                     help="k, or comma-separated choices picked by leave-one-trajectory-out MSE "
                          f"(default {','.join(map(str, DEFAULT_K_CHOICES))})")
    lib.add_argument("--weights", type=_weights, default=[1.0, 1.0, 1.0],
                     help="weights of the tactile, audio and pose distances (default 1,1,1; "
                          "0 removes an input)")
    lib.add_argument("--rate", type=float, default=15.0,
                     help="the rate of the policy the library is for, Hz (controller.policy_rate, "
                          "default 15): trajectories at another rate are refused")
    lib.add_argument("--search", choices=SEARCH_METHODS, default="auto",
                     help="nearest-neighbour search (both exact; default auto: numpy up to 256 "
                          "keys, faiss above)")
    add_json_argument(lib)
    lib.set_defaults(run=_build_library)

    from mimictouch_drake.learning.mulsa_config import MulsaConfig

    defaults = MulsaConfig()
    mulsa = commands.add_parser(
        "train-mulsa", help="the MULSA baseline (a multimodal behaviour-cloning transformer) on "
                            "a dataset's successful trajectories, with the kNN library's inputs; "
                            "rerunning the same command resumes after the last finished epoch")
    source = mulsa.add_mutually_exclusive_group(required=True)
    source.add_argument("--dataset", help="dataset file (.h5): the library's demos (their "
                        "successful trajectories), embedded with --encoders")
    source.add_argument("--library", help="or a kNN library file (build-library): its keys, "
                        "without embedding again")
    mulsa.add_argument("--encoders", help=ENCODERS_HELP + "; needed with --dataset, checked "
                       "against the library's with --library")
    mulsa.add_argument("--out", required=True, help="folder for mulsa.pt, checkpoint.pt, "
                       "config.json and training_curve.png")
    mulsa.add_argument("--epochs", type=int, help=f"total epochs (default {defaults.epochs})")
    mulsa.add_argument("--learning_rate", type=float, default=defaults.learning_rate,
                       help=f"AdamW learning rate (default {defaults.learning_rate:g})")
    mulsa.add_argument("--batch_size", type=int, default=defaults.batch_size,
                       help=f"samples per step (default {defaults.batch_size})")
    mulsa.add_argument("--d_model", type=int, default=defaults.d_model,
                       help=f"width of each input's token (default {defaults.d_model})")
    mulsa.add_argument("--heads", type=int, default=defaults.heads,
                       help=f"attention heads (default {defaults.heads})")
    mulsa.add_argument("--dropout", type=float, default=defaults.dropout,
                       help=f"dropout in attention and head (default {defaults.dropout:g})")
    mulsa.add_argument("--rate", type=float, default=15.0,
                       help="with --dataset: the rate of the policy it is for, Hz (default 15): "
                            "trajectories at another rate are refused")
    mulsa.add_argument("--device", default="cpu", help="torch device (cpu, cuda, auto)")
    mulsa.add_argument("--threads", type=int, default=1,
                       help="torch CPU threads while training (default 1: fastest for this "
                            "small network)")
    mulsa.add_argument("--seed", type=int, default=0, help="seed of weights, order and dropout")
    add_json_argument(mulsa)
    mulsa.set_defaults(run=_train_mulsa)

    off = commands.add_parser(
        "offline-eval", help="the paper's MSE of the kNN policy on a noisy test set")
    off.add_argument("--library", required=True, help="library file (mimictouch build-library)")
    off.add_argument("--test", required=True, help="test dataset (.h5); its successful "
                                                   "trajectories are scored")
    off.add_argument("--encoders", help=ENCODERS_HELP + "; default: the library's own when they "
                                        "were random")
    off.add_argument("--seed", type=int, default=0, help="seed of the noise (default 0)")
    off.add_argument("--position_noise", type=float, default=0.03,
                     help="half-width (m) of the uniform noise per translation axis (default 0.03)")
    off.add_argument("--tactile_sigma", type=float, default=100.0,
                     help="Gaussian sigma on pixel values 0-255 (default 100)")
    off.add_argument("--audio_sigma", type=float, default=0.4,
                     help="Gaussian sigma on audio scaled to [0, 1] (default 0.4)")
    off.add_argument("--mulsa", metavar="DIR", help="also score a MULSA (train-mulsa --out, or "
                     "its mulsa.pt) on the same noisy observations")
    off.add_argument("--ablation", action="store_true",
                     help="also score the modality ablation: pose only (none), T, A, T+A")
    add_json_argument(off)
    off.set_defaults(run=_offline_eval)
