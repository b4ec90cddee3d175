"""`mimictouch evaluate`: closed-loop rollouts of a policy (see mimictouch_drake/eval/rollouts.py)."""

from __future__ import annotations

import argparse
import json


def _add_policy_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--library", help="knn: the demonstration library file")
    parser.add_argument("--encoders", help="knn: the encoder checkpoint directory the library was "
                        "built with (or random-<profile>-<seed>)")
    parser.add_argument("--demo", help="openloop: the dataset holding the demo to replay")
    parser.add_argument("--demo_index", type=int, default=0,
                        help="openloop: which trajectory of --demo to replay (default 0)")
    parser.add_argument("--n", type=int, default=25, help="number of rollouts (default 25)")
    parser.add_argument("--seed", type=int, default=0,
                        help="rollout i starts from the start pose drawn with seed K + i")
    parser.add_argument("--processes", type=int,
                        help="worker processes (default: one per core, at most --n)")


def _spec(args):
    from mimictouch_drake.eval.rollouts import PolicySpec

    return PolicySpec(args.policy, library=args.library, encoders=args.encoders, demo=args.demo,
                      demo_index=args.demo_index)


def _percent(x: float) -> str:
    return f"{100 * x:.0f}%"


def DescribeEvaluation(label: str, summary: dict) -> str:
    return (f"{label}: {summary['successes']}/{summary['n']} successes "
            f"({_percent(summary['success_rate'])}, 95% Wilson interval "
            f"{_percent(summary['ci_low'])}-{_percent(summary['ci_high'])}) in "
            f"{summary['wall_time_s']:.0f} s")


def _evaluate(args, load_scenario) -> int:
    from mimictouch_drake.eval.rollouts import Evaluate, MakePolicy, RolloutScenario

    scenario = load_scenario(args)
    spec = _spec(args)
    spec.validate()
    if args.graphviz:
        from mimictouch_drake.graphviz import WriteDiagramPicture
        from mimictouch_drake.simulation import MakeInsertionDiagram

        s = RolloutScenario(scenario, args.seed)
        WriteDiagramPicture(MakeInsertionDiagram(s, policy=MakePolicy(spec, s)), args.graphviz)
    evaluation = Evaluate(scenario, spec, n=args.n, seed=args.seed, processes=args.processes,
                          csv_path=args.csv, replays_dir=args.replays)
    summary = evaluation.summary()
    print(DescribeEvaluation(f"{args.policy} on {args.scenario_name}", summary))
    print(f"outcomes written to {args.csv}")
    for label, path in evaluation.replays.items():
        print(f"replay of a {label}: {path}")
    if args.json:
        print(json.dumps(summary))
    return 0


def add_commands(commands, add_scenario_arguments, load_scenario) -> None:
    ev = commands.add_parser(
        "evaluate", help="closed-loop rollouts of a policy from randomized start poses: "
                         "k/N successes with a 95%% Wilson interval")
    add_scenario_arguments(ev)
    ev.add_argument("--policy", required=True, choices=["knn", "openloop", "scripted"])
    _add_policy_arguments(ev)
    ev.add_argument("--csv", default="rollouts.csv",
                    help="file for the outcome of every rollout (default rollouts.csv)")
    ev.add_argument("--replays", metavar="DIR",
                    help="write Meshcat replays of one success and one failure into DIR")
    ev.add_argument("--json", action="store_true", help="print a JSON summary as the last line")
    ev.set_defaults(run=lambda args: _evaluate(args, load_scenario))
