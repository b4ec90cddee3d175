"""`mimictouch paper`: the paper's experiments in one resumable run, and its report
(eval/paper.py)."""

from __future__ import annotations

import argparse


def _paper(args) -> int:
    import time
    from pathlib import Path

    from mimictouch_drake.cli.common import load_scenario, open_backend, print_json
    from mimictouch_drake.eval.paper import FULL, QUICK, RunPaper

    if args.processes is not None and args.processes < 1:
        raise ValueError(f"--processes: must be >= 1, got {args.processes}")
    if args.seed < 0:
        raise ValueError(f"--seed: must be >= 0, got {args.seed}")
    start = time.perf_counter()
    scenario = load_scenario(args)
    with open_backend(args) as backend:
        result = RunPaper(scenario, scenario_name=args.scenario_name, out=args.out,
                          size=QUICK if args.quick else FULL, seed=args.seed,
                          processes=args.processes, backend=backend,
                          scenario_file=args.scenario_file,
                          say=lambda text: print(text, flush=True))
    wall = time.perf_counter() - start
    print(f"paper: report written to {Path(args.out) / 'report.md'} in {wall:.0f} s")
    print_json(args, {"out": str(args.out), "stage_times_s": result.stage_times_s,
                      "skipped": result.skipped, "expected_s": result.expected_s,
                      "wall_time_s": wall, "numbers": result.numbers})
    return 0


def add_commands(commands: argparse._SubParsersAction) -> None:
    from mimictouch_drake.cli.common import (add_backend_arguments, add_json_argument,
                                             add_run_folder_arguments, add_scenario_arguments)

    paper = commands.add_parser(
        "paper", help="the paper's experiments in one run: the pipeline, MULSA, the demo "
                      "sources (Table 1), the modality ablation and the generalization table "
                      "(Table 2); runs what is missing in --out and writes report.md")
    add_scenario_arguments(paper)
    add_run_folder_arguments(paper, quick_help="every stage at a toy size (minutes)")
    add_backend_arguments(paper)
    add_json_argument(paper)
    paper.set_defaults(run=_paper)
