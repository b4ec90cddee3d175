"""`mimictouch train-encoders` (BYOL for touch, BYOL-A for sound, on a demonstration dataset) and
`mimictouch eval-encoders` (how well the embeddings retrieve the contact phase)."""

from __future__ import annotations

import argparse

from mimictouch_drake.cli.common import add_json_argument, print_json


def _train_encoders(args) -> int:
    from mimictouch_drake.learning.training import train_encoders

    report = train_encoders(args.dataset, args.out, args.profile, epochs=args.epochs,
                            device=args.device, seed=args.seed)
    if report.resumed_from and report.resumed_from >= report.epochs:
        print(f"{args.out}: already trained for {report.epochs} epoch(s); nothing to do "
              "(give a larger --epochs to continue)")
    elif report.resumed_from:
        print(f"resumed {args.out} after epoch {report.resumed_from}")
    print(f"{args.profile} encoders, {report.epochs} epoch(s) of {report.samples} samples: final loss "
          f"tactile {report.tactile_loss:.4f}, audio {report.audio_loss:.4f}; "
          f"{report.samples_per_s:.1f} samples/s, {report.wall_time_s:.1f} s wall; written to "
          f"{args.out} (encoders.pt, checkpoint.pt, config.json, training_curve.png)")
    r = report.asdict()
    print_json(args, {"epochs": r["epochs"], "resumed_from": r["resumed_from"],
                      "final_tactile_loss": r["tactile_loss"], "final_audio_loss": r["audio_loss"],
                      "samples_per_s": r["samples_per_s"], "wall_time_s": r["wall_time_s"],
                      "samples": r["samples"], "out_dir": r["out_dir"], "history": r["history"]})
    return 0


def _add_train_command(commands: argparse._SubParsersAction) -> None:
    train = commands.add_parser(
        "train-encoders", help="train the tactile (BYOL) and audio (BYOL-A) encoders; rerunning "
                               "the same command resumes after the last finished epoch")
    train.add_argument("--dataset", required=True, help="dataset file (.h5)")
    train.add_argument("--out", required=True, help="folder for encoders.pt, checkpoint.pt, "
                       "config.json and training_curve.png")
    train.add_argument("--profile", default="cpu", choices=["cpu", "paper"],
                       help="cpu: ResNet-18 at 128 px, 512-d audio (default); paper: ResNet-50 at "
                            "256 px, 2048-d both (for a GPU)")
    train.add_argument("--epochs", type=int, help="total epochs (default: the profile's)")
    train.add_argument("--device", default="cpu", help="torch device (cpu, cuda, auto)")
    train.add_argument("--seed", type=int, default=0, help="seed of weights, order and augmentations")
    add_json_argument(train)
    train.set_defaults(run=_train_encoders)


def _eval_encoders(args) -> int:
    from tqdm import tqdm

    from mimictouch_drake.data.dataset import read_dataset
    from mimictouch_drake.eval.encoder_eval import (FEATURES, evaluate_encoders, labelled_indices,
                                                    plot_embeddings)
    from mimictouch_drake.learning.encoders import Encoders

    trajectories = read_dataset(args.dataset, load_raw=False)
    encoders = Encoders.load(args.encoders, device=args.device)
    random_encoders = Encoders.random(profile=encoders.profile, seed=args.random_seed,
                                      device=args.device)
    n = sum(len(k) for k in labelled_indices(trajectories, args.dataset))
    with tqdm(total=4 * n, desc="embed", unit="sample") as bar:
        evaluation = evaluate_encoders(trajectories, encoders, random_encoders, k=args.k,
                                       held_out_share=args.held_out, seed=args.seed,
                                       where=args.dataset, progress=bar)
    r = evaluation.report
    print(f"{args.dataset}: {r['labelled_samples']} labelled samples of {r['trajectories']} "
          f"trajectories; {len(r['held_out_trajectories'])} trajectories ({r['held_out_samples']} "
          f"samples) held out; {r['k']}-NN, L2")
    print("  phase counts (train / held out): " + ", ".join(
        f"{p} {r['train_phase_counts'][p]} / {r['held_out_phase_counts'][p]}"
        for p in r["train_phase_counts"]))
    print(f"  always '{r['majority_phase']}' (the majority): {100 * r['majority_accuracy']:.1f}%")
    for name in FEATURES:
        d = r["details"][name]
        print(f"  {name:15s} {d['dim']:5d}-d: accuracy {100 * d['accuracy']:5.1f}%, balanced "
              f"{100 * d['balanced_accuracy']:5.1f}%")
    if args.plot:
        plot_embeddings(evaluation, args.plot)
        print(f"plot written to {args.plot}")
    print_json(args, r)
    return 0


def _add_eval_command(commands: argparse._SubParsersAction) -> None:
    ev = commands.add_parser(
        "eval-encoders", help="nearest-neighbour retrieval of the contact phase on held-out "
                              "trajectories: trained vs random-init encoders vs raw inputs")
    ev.add_argument("--dataset", required=True, help="dataset file (.h5) with phase labels "
                    "(simulated human demonstrations)")
    ev.add_argument("--encoders", required=True, help="trained encoders' directory "
                    "(train-encoders --out)")
    ev.add_argument("--k", type=int, default=1, help="neighbours that vote (default 1)")
    ev.add_argument("--held_out", type=float, default=0.3,
                    help="share of the trajectories held out (default 0.3)")
    ev.add_argument("--seed", type=int, default=0, help="seed of the train / held-out split")
    ev.add_argument("--random_seed", type=int, default=0,
                    help="seed of the random-init encoders baseline")
    ev.add_argument("--device", default="cpu", help="torch device of the encoders (default cpu)")
    ev.add_argument("--plot", metavar="PNG", help="also write a PCA plot of the embeddings")
    add_json_argument(ev)
    ev.set_defaults(run=_eval_encoders)


def add_commands(commands: argparse._SubParsersAction) -> None:
    _add_train_command(commands)
    _add_eval_command(commands)
