"""The `train-encoders` command: BYOL (tactile) and BYOL-A (audio) on a demonstration dataset."""

from __future__ import annotations

import json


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
    if args.json:
        r = report.asdict()
        print(json.dumps({"epochs": r["epochs"], "resumed_from": r["resumed_from"],
                          "final_tactile_loss": r["tactile_loss"], "final_audio_loss": r["audio_loss"],
                          "samples_per_s": r["samples_per_s"], "wall_time_s": r["wall_time_s"],
                          "samples": r["samples"], "out_dir": r["out_dir"], "history": r["history"]}))
    return 0


def add_commands(commands, add_scenario_arguments, load_scenario) -> None:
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
    train.add_argument("--json", action="store_true", help="print a JSON summary as the last line")
    train.set_defaults(run=_train_encoders)
