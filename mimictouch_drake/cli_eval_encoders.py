"""The `eval-encoders` command: how well the embeddings retrieve the contact phase."""

from __future__ import annotations

import json


def _eval_encoders(args) -> int:
    from tqdm import tqdm

    from mimictouch_drake.data.dataset import read_dataset
    from mimictouch_drake.eval.encoder_eval import (FEATURES, evaluate_encoders,
                                                    labelled_indices, plot_embeddings)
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
    if args.json:
        print(json.dumps(r))
    return 0


def add_commands(commands, add_scenario_arguments, load_scenario) -> None:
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
    ev.add_argument("--json", action="store_true", help="print a JSON summary as the last line")
    ev.set_defaults(run=_eval_encoders)
