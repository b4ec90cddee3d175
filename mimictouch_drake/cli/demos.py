"""`mimictouch collect`, `paper-sets`, `ingest` and `dataset info`: demonstrations and datasets."""

from __future__ import annotations

import argparse

from mimictouch_drake.cli.common import (add_json_argument, add_scenario_arguments, load_scenario,
                                         print_json)


PROCESSES_HELP = ("worker processes the demos run in (default: one per core; 1 runs them in this "
                  "process); the demos and their order are the same whatever the number")


def _collect(args) -> int:
    from mimictouch_drake.demos.collect import Collect

    report = Collect(args.source, load_scenario(args), scenario_name=args.scenario_name, n=args.n,
                     seed=args.seed, out=args.out, reset_time=args.reset_time,
                     processes=args.processes).asdict()
    print(f"{args.source}: {report['usable']}/{report['n']} usable ({report['successes']} "
          f"successes) in {report['sim_hours'] * 60:.1f} simulated minutes: "
          f"{report['traj_per_hour']:.0f} usable trajectories per hour, usable share "
          f"{100 * report['usable_share']:.0f}%; written to {args.out}")
    print_json(args, report)
    return 0


def _paper_sets(args) -> int:
    from mimictouch_drake.demos.collect import CollectPaperSets

    sizes = {"representation": args.representation, "library": args.library, "test": args.test}
    reports = CollectPaperSets(load_scenario(args), scenario_name=args.scenario_name, out_dir=args.out_dir,
                               seed=args.seed, sizes=sizes, processes=args.processes)
    for name, r in reports.items():
        print(f"{name}: {r['n']} demos, {r['usable']} usable -> {args.out_dir}/{name}.h5")
    print_json(args, reports)
    return 0


def _ingest(args) -> int:
    from tqdm import tqdm

    from mimictouch_drake.data.dataset import append_trajectories, dataset_info
    from mimictouch_drake.demos.ingest import ingest_recording

    trajectories = [ingest_recording(d) for d in tqdm(args.recordings, desc="ingest", unit="recording")]
    append_trajectories(args.out, trajectories)
    info = dataset_info(args.out)
    print(f"{len(trajectories)} recording(s), {sum(len(t) for t in trajectories)} samples added to "
          f"{args.out} (now {info['trajectories']} trajectories, {info['samples']} samples)")
    print_json(args, {"added": len(trajectories), **info})
    return 0


def _dataset_info(args) -> int:
    from mimictouch_drake.data.dataset import dataset_info, verify_dataset

    info = dataset_info(args.file)
    print(f"{args.file}: {info['trajectories']} trajectories, {info['samples']} samples at "
          f"{info['rate_hz']} Hz; audio windows of {info['audio_window_samples']} samples at "
          f"{info['audio_rate_hz']} Hz; sources {info['by_source']}; outcomes {info['by_outcome']}")
    code = 0
    if args.verify:
        check = verify_dataset(args.file)
        info["verify"] = check
        for problem in check["corrupt"]:
            print(f"  corrupt: {problem}")
        if check["unprotected"]:
            print(f"  {len(check['unprotected'])} arrays have no checksum (written before "
                  f"checksums), e.g. {check['unprotected'][0]}: their bytes cannot be checked")
        print(f"verify: {check['arrays']} arrays of {check['trajectories']} trajectories read "
              f"({check['bytes'] / 1e6:.1f} MB): " + (
                  "every checksum matches" if check["ok"] else
                  f"{len(check['corrupt'])} corrupt; do not use this file"))
        code = 0 if check["ok"] else 1
    print_json(args, info)
    return code


def add_commands(commands: argparse._SubParsersAction) -> None:
    col = commands.add_parser("collect", help="collect demonstrations from a simulated source")
    add_scenario_arguments(col)
    col.add_argument("--source", required=True, choices=["human", "spacemouse", "handguided"])
    col.add_argument("--n", type=int, required=True, help="number of demos")
    col.add_argument("--seed", type=int, default=0, help="seed of the first demo")
    col.add_argument("--out", required=True, help="dataset file (.h5); appended to if it exists")
    col.add_argument("--reset_time", type=float, default=None,
                     help="simulated seconds to reset between attempts (for throughput); default: "
                          "the source's, from the paper's Table 1 (demos/collect.py)")
    col.add_argument("--processes", type=int, help=PROCESSES_HELP)
    add_json_argument(col)
    col.set_defaults(run=_collect)

    sets = commands.add_parser(
        "paper-sets", help="the paper's human sets: 100 mixed, 20 library, 10 test trajectories")
    add_scenario_arguments(sets)
    sets.add_argument("--out_dir", required=True, help="new folder for representation.h5, "
                      "library.h5 and test.h5")
    sets.add_argument("--seed", type=int, default=0)
    sets.add_argument("--representation", type=int, default=100, help="mixed-quality demos")
    sets.add_argument("--library", type=int, default=20, help="good demos for the library")
    sets.add_argument("--test", type=int, default=10, help="held-out good demos")
    sets.add_argument("--processes", type=int, help=PROCESSES_HELP)
    add_json_argument(sets)
    sets.set_defaults(run=_paper_sets)

    ing = commands.add_parser("ingest", help="turn recording directories into dataset trajectories")
    ing.add_argument("recordings", nargs="+", metavar="RECORDING_DIR",
                     help="recording directories (layout: mimictouch_drake/demos/ingest.py)")
    ing.add_argument("--out", required=True, help="dataset file (.h5); appended to if it exists")
    add_json_argument(ing)
    ing.set_defaults(run=_ingest)

    data = commands.add_parser("dataset", help="inspect a dataset file")
    data_commands = data.add_subparsers(dest="dataset_command", required=True)
    info = data_commands.add_parser("info", help="counts, rates and window size of a dataset")
    info.add_argument("file", help="dataset file (.h5)")
    info.add_argument("--verify", action="store_true",
                      help="also read every array, checking its checksum (exit 1 if one fails)")
    info.add_argument("--json", action="store_true", help="print the summary as JSON on the last line")
    info.set_defaults(run=_dataset_info)
