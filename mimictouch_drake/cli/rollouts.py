"""`mimictouch evaluate` (closed-loop rollouts of a policy, mimictouch_drake/eval/rollouts.py),
`mimictouch ablation` (none / T / A / T+A, mimictouch_drake/eval/ablation.py) and
`mimictouch pipeline` (demos -> encoders -> library -> residual SAC -> closed loop,
mimictouch_drake/eval/pipeline.py)."""

from __future__ import annotations

import argparse
from dataclasses import asdict
from pathlib import Path

from mimictouch_drake.cli.common import (ENCODERS_HELP, add_backend_arguments, add_json_argument,
                                         add_run_folder_arguments, add_scenario_arguments,
                                         load_scenario, open_backend, print_json)

PROCESSES_HELP = ("workers (default: one per core, or per CPU of the Ray cluster, at most --n)")


def _add_policy_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--library", help="knn: the demonstration library file")
    parser.add_argument("--encoders", help="knn: " + ENCODERS_HELP)
    parser.add_argument("--residual", help="residual: a train-residual folder (or its "
                        "residual.pt), on top of the kNN policy of --library and --encoders")
    parser.add_argument("--mulsa", help="mulsa: a train-mulsa folder (or its mulsa.pt); with "
                        "--encoders, those it was trained on")
    parser.add_argument("--demo", help="openloop: the dataset holding the demo to replay")
    parser.add_argument("--demo_index", type=int, default=0,
                        help="openloop: which trajectory of --demo to replay (default 0)")
    parser.add_argument("--n", type=int, default=25, help="number of rollouts (default 25)")
    parser.add_argument("--seed", type=int, default=0,
                        help="rollout i starts from the start pose drawn with seed K + i")
    parser.add_argument("--processes", type=int, help=PROCESSES_HELP)
    add_backend_arguments(parser)


def _spec(args):
    from mimictouch_drake.policies.factory import PolicySpec

    return PolicySpec(args.policy, library=args.library, encoders=args.encoders, demo=args.demo,
                      demo_index=args.demo_index, residual=args.residual, mulsa=args.mulsa)


def _percent(x: float) -> str:
    return f"{100 * x:.0f}%"


def DescribeEvaluation(label: str, summary: dict) -> str:
    return (f"{label}: {summary['successes']}/{summary['n']} successes "
            f"({_percent(summary['success_rate'])}, 95% Wilson interval "
            f"{_percent(summary['ci_low'])}-{_percent(summary['ci_high'])}) in "
            f"{summary['wall_time_s']:.0f} s")


def _evaluate(args) -> int:
    from mimictouch_drake.eval.rollouts import Evaluate, WriteRolloutDiagram

    scenario = load_scenario(args)
    spec = _spec(args)
    spec.validate()
    if args.graphviz:
        WriteRolloutDiagram(scenario, spec, args.seed, args.graphviz)
    with open_backend(args) as backend:
        evaluation = Evaluate(scenario, spec, n=args.n, seed=args.seed, processes=args.processes,
                              csv_path=args.csv, replays_dir=args.replays, backend=backend)
    summary = evaluation.summary()
    print(DescribeEvaluation(f"{args.policy} on {args.scenario_name}", summary))
    if evaluation.retried:
        print(f"run again after their worker died: seeds {evaluation.retried}")
    print(f"outcomes written to {args.csv}")
    for label, path in evaluation.replays.items():
        print(f"replay of a {label}: {path}")
    print_json(args, summary)
    return 0


def _ablation(args) -> int:
    import time

    from mimictouch_drake.eval.ablation import RunAblation
    from mimictouch_drake.eval.rollouts import WriteRolloutDiagram
    from mimictouch_drake.policies.factory import PolicySpec

    start = time.perf_counter()
    scenario = load_scenario(args)
    if args.graphviz:
        spec = PolicySpec("knn", library=args.library, encoders=args.encoders)
        spec.validate()
        WriteRolloutDiagram(scenario, spec, args.seed, args.graphviz)
    with open_backend(args) as backend:
        rows = RunAblation(scenario, scenario_name=args.scenario_name,
                           library=args.library, encoders=args.encoders, test=args.test, n=args.n,
                           seed=args.seed, out_dir=args.out, processes=args.processes,
                           backend=backend)
    print((Path(args.out) / "ablation.md").read_text())
    print(f"written to {args.out}/ablation.md and ablation.csv (rollouts_<setting>.csv: every "
          "rollout)")
    settings = {r.modality: {k: v for k, v in asdict(r).items() if k != "modality"} for r in rows}
    print_json(args, {"settings": settings, "wall_time_s": time.perf_counter() - start})
    return 0


def _pipeline(args) -> int:
    import time

    from mimictouch_drake.eval.pipeline import RunPipeline
    from mimictouch_drake.eval.rollouts import WriteRolloutDiagram
    from mimictouch_drake.policies.factory import PolicySpec

    start = time.perf_counter()
    scenario = load_scenario(args)
    with open_backend(args) as backend:
        result = RunPipeline(scenario, scenario_name=args.scenario_name, out=args.out,
                             quick=args.quick, seed=args.seed, processes=args.processes,
                             scenario_file=args.scenario_file, backend=backend)
    if args.graphviz:
        spec = PolicySpec("knn", library=str(Path(args.out) / "library.npz"),
                          encoders=str(Path(args.out) / "encoders"))
        WriteRolloutDiagram(scenario, spec, args.seed, args.graphviz)
    print((Path(args.out) / "report.md").read_text())
    wall = time.perf_counter() - start
    print(f"pipeline: report written to {args.out}/report.md in {wall:.0f} s")
    n = result.numbers
    print_json(args, {"offline_mse": n["offline_mse"], **n["rollouts"], "shifts": n["shifts"],
                      "residual_sac": n["residual_sac"],
                      "residual_vs_knn_p": n["residual_vs_knn_p"],
                      "knn_vs_random_p": n["knn_vs_random_p"],
                      "encoder_retrieval": {f: n["encoder_retrieval"]["details"][f] for f in
                                            ("tactile", "random_tactile", "audio",
                                             "random_audio")},
                      "stage_times_s": result.stage_times_s, "wall_time_s": wall})
    return 0


def add_commands(commands: argparse._SubParsersAction) -> None:
    ev = commands.add_parser(
        "evaluate", help="closed-loop rollouts of a policy from randomized start poses: "
                         "k/N successes with a 95%% Wilson interval")
    add_scenario_arguments(ev)
    ev.add_argument("--policy", required=True,
                    choices=["knn", "openloop", "scripted", "residual", "mulsa"])
    _add_policy_arguments(ev)
    ev.add_argument("--csv", required=True,
                    help="file for the outcome of every rollout, written as each finishes; "
                         "rerunning the same evaluation onto it runs only the missing seeds")
    ev.add_argument("--replays", metavar="DIR",
                    help="write Meshcat replays of one success and one failure into DIR")
    add_json_argument(ev)
    ev.set_defaults(run=_evaluate)

    ab = commands.add_parser(
        "ablation", help="the modality ablation: none (pose only) / T / A / T+A, offline MSE on "
                         "the noisy test set and closed-loop success rates")
    add_scenario_arguments(ab)
    ab.add_argument("--library", required=True, help="the demonstration library file")
    ab.add_argument("--encoders", required=True, help="the encoder checkpoint directory the "
                    "library was built with (or random-<profile>-<seed>)")
    ab.add_argument("--test", required=True, help="held-out demonstrations (.h5) for the MSE")
    ab.add_argument("--n", type=int, default=25, help="rollouts per setting (default 25)")
    ab.add_argument("--seed", type=int, default=0, help="seed of the first rollout (and of the "
                    "test-set noise)")
    ab.add_argument("--processes", type=int, help=PROCESSES_HELP)
    add_backend_arguments(ab)
    ab.add_argument("--out", required=True, help="folder for ablation.md, ablation.csv and the "
                    "rollout outcomes")
    add_json_argument(ab)
    ab.set_defaults(run=_ablation)

    pipe = commands.add_parser(
        "pipeline", help="the pipeline on a scenario: collect human demos, train the encoders "
                         "(cpu profile) and measure their contact-phase retrieval against "
                         "random encoders, build the library (and one keyed by the random "
                         "encoders), train the residual with SAC, evaluate open-loop replay, "
                         "kNN, kNN with random encoders and kNN + residual in closed loop on "
                         "the scenario and zero-shot on the four Shift directions, write a "
                         "report")
    add_scenario_arguments(pipe)
    add_run_folder_arguments(pipe, quick_help="a small version in a few minutes")
    add_backend_arguments(pipe)
    add_json_argument(pipe)
    pipe.set_defaults(run=_pipeline)
