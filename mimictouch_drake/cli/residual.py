"""`mimictouch train-residual`: residual SAC on top of the kNN policy (mimictouch_drake/rl)."""

from __future__ import annotations

import argparse

from mimictouch_drake.cli.common import (ENCODERS_HELP, add_backend_arguments, add_json_argument,
                                         add_scenario_arguments, load_scenario, open_backend,
                                         print_json)


def _train_residual(args: argparse.Namespace) -> int:
    from mimictouch_drake.rl.training import TrainingConfig, TrainResidual

    scenario = load_scenario(args)
    if args.base == "knn" and not (args.library and args.encoders):
        raise ValueError("train-residual: the kNN base needs --library and --encoders")
    if not args.encoders:
        raise ValueError("train-residual: needs --encoders (the residual observes y_T and y_A)")
    overrides = {k: getattr(args, k) for k in ("episodes_per_iteration", "seed_episodes",
                                               "eval_episodes", "eval_every", "batch_size",
                                               "updates_per_step", "critic_burn_in_updates",
                                               "actor_learning_rate", "embedding_components",
                                               "residual_pull", "exploration_noise_exponent")
                 if getattr(args, k) is not None}
    config = TrainingConfig(seed=args.seed, **overrides)
    if args.graphviz:
        from mimictouch_drake.graphviz import WriteDiagramPicture
        from mimictouch_drake.policies.factory import LoadEncoders
        from mimictouch_drake.policies.knn.library import DemoLibrary
        from mimictouch_drake.policies.residual.observation import ObservationNormalizer
        from mimictouch_drake.rl.env import ResidualEnv

        encoders = LoadEncoders(args.encoders)
        library = DemoLibrary.load(args.library, encoders=encoders) if args.library else None
        if library is not None:
            env = ResidualEnv(scenario, encoders=encoders, library=library,
                              normalizer=ObservationNormalizer.from_library(
                                  library, components=config.embedding_components))
            WriteDiagramPicture(env.diagram, args.graphviz)
    with open_backend(args) as backend:
        result = TrainResidual(scenario, encoders=args.encoders,
                               library=args.library if args.base == "knn" else None,
                               scenario_name=args.scenario_name, out=args.out,
                               episodes=args.episodes, hours=args.hours, config=config,
                               reward={"step_offset": args.reward_offset},
                               processes=args.processes, device=args.device,
                               threads=args.threads, progress=not args.no_progress,
                               backend=backend)
    s = result.summary()
    print(f"train-residual on {args.scenario_name}: {s['episodes']} episodes, {s['env_steps']} "
          f"steps in {s['wall_time_s']:.0f} s{' (resumed)' if result.resumed else ''}; held-out "
          f"success {100 * s['success_rate']:.0f}% (95% Wilson {100 * s['ci_low']:.0f}-"
          f"{100 * s['ci_high']:.0f}%), base alone {100 * s['knn_success_rate']:.0f}%; "
          f"residual.pt holds the actor after {s['selected_episodes']} episodes (held-out "
          f"{100 * s['selected_success_rate']:.0f}%, the best evaluation; report success on "
          f"other seeds), residual_last.pt the last; written to {args.out}")
    print_json(args, s)
    return 0


def add_commands(commands: argparse._SubParsersAction) -> None:
    tr = commands.add_parser(
        "train-residual", help="train a residual policy with SAC on top of the frozen kNN policy "
                               "(checkpoint, residual.pt and the learning curve in --out; "
                               "resumes)")
    add_scenario_arguments(tr)
    tr.add_argument("--library", help="the demonstration library file (the kNN base)")
    tr.add_argument("--encoders", help=ENCODERS_HELP + "; the library's, for the kNN base")
    tr.add_argument("--base", choices=["knn", "scripted"], default="knn",
                    help="base policy: the kNN policy (default) or the scripted insertion")
    tr.add_argument("--out", required=True, help="folder for the checkpoint, residual.pt and "
                    "the learning curve (a second run resumes)")
    tr.add_argument("--episodes", type=int, help="training episodes in all (budget)")
    tr.add_argument("--hours", type=float, help="wall-clock hours in all (budget)")
    tr.add_argument("--eval_every", type=int, help="evaluate on the held-out seeds every M "
                    "training episodes (default 20)")
    tr.add_argument("--eval_episodes", type=int, help="held-out seeds per evaluation (default 10)")
    tr.add_argument("--episodes_per_iteration", type=int,
                    help="new episodes per iteration (default 5, the paper's)")
    tr.add_argument("--seed_episodes", type=int,
                    help="base-only episodes that seed the replay buffer (default 5)")
    tr.add_argument("--batch_size", type=int, help="SAC minibatch (default 256)")
    tr.add_argument("--updates_per_step", type=float,
                    help="SAC updates per new environment step (default 1)")
    tr.add_argument("--critic_burn_in_updates", type=int,
                    help="first SAC updates that train the critics only (default 1000)")
    tr.add_argument("--actor_learning_rate", type=float,
                    help="the actor's learning rate (default: SAC's 3e-4, the critics' too)")
    tr.add_argument("--residual_pull", type=float,
                    help="weight of the actor's pull toward the zero residual, in returns "
                    "(default 0: SAC's own actor loss)")
    tr.add_argument("--exploration_noise_exponent", type=float,
                    help="spectral exponent of the training episodes' exploration noise: 0 "
                    "SAC's white noise (default), 1 pink (held corrections; docs/residual.md)")
    tr.add_argument("--embedding_components", type=int,
                    help="observe each embedding as its first M whitened principal components "
                    "over the library (default: the full normalized embeddings)")
    tr.add_argument("--reward_offset", type=float, default=0.0,
                    help="added to the reward of every unsuccessful step (default 0, the paper's "
                    "formula; -0.5 makes succeeding sooner pay more: README, Residual SAC)")
    tr.add_argument("--processes", type=int, help="episode workers (default: one per core, or per "
                    "CPU of the Ray cluster); the SAC updates stay in this process")
    add_backend_arguments(tr)
    tr.add_argument("--device", default="cpu", choices=["cpu", "cuda", "auto"],
                    help="device of the SAC updates (default cpu)")
    tr.add_argument("--threads", type=int, default=1, help="torch threads of the SAC updates "
                    "on the CPU (default 1: more were 17x slower on a loaded 2-core machine)")
    tr.add_argument("--seed", type=int, default=0, help="seed of SAC and of the episodes")
    tr.add_argument("--no_progress", action="store_true", help="no progress bar")
    add_json_argument(tr)
    tr.set_defaults(run=_train_residual)
