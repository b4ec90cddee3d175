"""The `mimictouch` command."""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import threading
from pathlib import Path

from mimictouch_drake import INSERTION_SCENARIOS

DEFAULT_SCENARIO_FILE = INSERTION_SCENARIOS

# Commands of the learning and evaluation stages live in their own modules, each with
# `add_commands(commands, add_scenario_arguments, load_scenario)` adding its subparsers.
_COMMAND_MODULES: tuple[str, ...] = ("mimictouch_drake.cli_rollouts",
                                     "mimictouch_drake.cli_eval_encoders",
                                     "mimictouch_drake.cli_policy",
                                     "mimictouch_drake.cli_encoders")


def _add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario_file", default=str(DEFAULT_SCENARIO_FILE),
                        help="YAML file of named scenarios (default: diagrams/insertion.yaml)")
    parser.add_argument("--scenario_name", default="Default",
                        help="scenario to load from the file (default: Default)")
    parser.add_argument("--scenario_text", default="{}",
                        help="YAML applied on top of the named scenario, e.g. '{start: {seed: 3}}'")
    parser.add_argument("--graphviz", metavar="FILE",
                        help="also write the diagram's Graphviz picture (.svg, .png or .dot)")


def _load(args):
    from mimictouch_drake.scenario import LoadScenario

    return LoadScenario(filename=args.scenario_file, scenario_name=args.scenario_name,
                        scenario_text=args.scenario_text)


def _simulate(args) -> int:
    from mimictouch_drake.files import WriteAtomically
    from mimictouch_drake.graphviz import WriteDiagramPicture
    from mimictouch_drake.simulation import InsertionEpisode

    scenario = _load(args)
    meshcat = None
    if args.meshcat or args.record:
        from pydrake.geometry import StartMeshcat

        meshcat = StartMeshcat()
    episode = InsertionEpisode(scenario, meshcat=meshcat, log_sensors=bool(args.save_sensors))
    if args.graphviz:
        WriteDiagramPicture(episode.diagram, args.graphviz)
    if args.record:
        meshcat.StartRecording(set_visualizations_while_recording=False)
    result = episode.run(duration=args.duration)
    if args.record:
        meshcat.StopRecording()
        meshcat.PublishRecording()
        WriteAtomically(Path(args.record), meshcat.StaticHtml().encode())
    if args.save_sensors:
        from mimictouch_drake.sensor_files import SaveSensorFiles

        written = SaveSensorFiles(episode.streams(), args.save_sensors)
        print(f"sensor files written to {args.save_sensors} ({len(written)} files: tactile PNGs, "
              "contact sheet, microphone WAV, spectrogram, streams.npz)")
    summary = result.summary()
    o = result.outcome
    print(f"scenario {args.scenario_name}: {'SUCCESS' if o.success else 'failure'}; "
          f"peg depth {1000 * o.peg_depth_m:.1f} mm below the rim, {o.lateral_offset_m * 1000:.1f} mm "
          f"off the axis, {'in' if o.in_grasp else 'out of'} the grasp; {o.actions} actions; "
          f"{result.sim_time_s:.2f} s simulated in {result.wall_time_s:.2f} s "
          f"({result.realtime_factor:.2f}x real time)")
    if args.record:
        print(f"replay written to {args.record}")
    if args.json:
        print(json.dumps(summary))
    return 0


def _diagram(args) -> int:
    from mimictouch_drake.graphviz import WriteDiagramPicture
    from mimictouch_drake.simulation import MakeInsertionDiagram

    diagram = MakeInsertionDiagram(_load(args))
    for path in filter(None, (args.out, args.graphviz)):
        WriteDiagramPicture(diagram, path, max_depth=args.max_depth)
        print(f"wrote {path}")
    return 0


def _sim_driver(args) -> int:
    from mimictouch_drake.hardware.bench import RunSimDriver

    scenario = _load(args)
    url = args.lcm_url or scenario.hardware.lcm_url
    panda = scenario.hardware.panda
    print(f"sim-driver: the simulated station on {url}: consuming {panda.command_channel} and "
          f"{panda.hand_command_channel}, publishing {panda.status_channel} and "
          f"{panda.hand_status_channel} ({panda.clock} clock); Ctrl-C stops it", flush=True)
    report = RunSimDriver(scenario, lcm_url=url, duration=args.duration or float("inf"),
                          realtime_rate=args.realtime_rate, graphviz=args.graphviz)
    print(f"sim-driver: {report['sim_time_s']:.2f} s simulated in {report['wall_time_s']:.2f} s; "
          f"{report['status_messages']} status messages, {report['commands_applied']} command "
          f"updates applied, {report['commands_expired']} expired")
    if args.json:
        print(json.dumps(report))
    return 0


def _collect(args) -> int:
    from mimictouch_drake.demos.collect import Collect

    report = Collect(args.source, _load(args), scenario_name=args.scenario_name, n=args.n,
                     seed=args.seed, out=args.out, reset_time=args.reset_time).asdict()
    print(f"{args.source}: {report['usable']}/{report['n']} usable ({report['successes']} "
          f"successes) in {report['sim_hours'] * 60:.1f} simulated minutes: "
          f"{report['traj_per_hour']:.0f} usable trajectories per hour, usable share "
          f"{100 * report['usable_share']:.0f}%; written to {args.out}")
    if args.json:
        print(json.dumps(report))
    return 0


def _paper_sets(args) -> int:
    from mimictouch_drake.demos.collect import CollectPaperSets

    sizes = {"representation": args.representation, "library": args.library, "test": args.test}
    reports = CollectPaperSets(_load(args), scenario_name=args.scenario_name, out_dir=args.out_dir,
                               seed=args.seed, sizes=sizes)
    for name, r in reports.items():
        print(f"{name}: {r['n']} demos, {r['usable']} usable -> {args.out_dir}/{name}.h5")
    if args.json:
        print(json.dumps(reports))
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
    if args.json:
        print(json.dumps({"added": len(trajectories), **info}))
    return 0


def _dataset_info(args) -> int:
    from mimictouch_drake.data.dataset import dataset_info

    info = dataset_info(args.file)
    print(f"{args.file}: {info['trajectories']} trajectories, {info['samples']} samples at "
          f"{info['rate_hz']} Hz; audio windows of {info['audio_window_samples']} samples at "
          f"{info['audio_rate_hz']} Hz; sources {info['by_source']}; outcomes {info['by_outcome']}")
    if args.json:
        print(json.dumps(info))
    return 0


def MakeParser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mimictouch", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)

    sim = commands.add_parser("simulate", help="run the scripted insertion on a scenario")
    _add_scenario_arguments(sim)
    sim.add_argument("--duration", type=float, help="simulate this long (s) instead of one episode")
    sim.add_argument("--meshcat", action="store_true", help="show the simulation in Meshcat")
    sim.add_argument("--record", metavar="HTML", help="write a standalone Meshcat replay file")
    sim.add_argument("--save-sensors", dest="save_sensors", metavar="DIR",
                     help="write the tactile frames (PNG, contact sheet), the microphone's WAV and "
                          "spectrogram, and the raw streams into DIR")
    sim.add_argument("--json", action="store_true", help="print a JSON summary as the last line")
    sim.set_defaults(run=_simulate)

    dia = commands.add_parser("diagram", help="write the Graphviz picture of the whole diagram")
    _add_scenario_arguments(dia)
    dia.add_argument("--out", required=True, help="output file: .svg, .png or .dot")
    dia.add_argument("--max_depth", type=int, default=2, help="how deep to expand subdiagrams")
    dia.set_defaults(run=_diagram)

    drv = commands.add_parser(
        "sim-driver", help="run the simulated station behind the Franka drivers' LCM protocol "
                           "(PANDA_COMMAND/PANDA_STATUS), for the hardware station to drive")
    _add_scenario_arguments(drv)
    drv.add_argument("--lcm_url", help="LCM URL (default: the scenario's hardware.lcm_url)")
    drv.add_argument("--duration", type=float, help="stop after this many simulated seconds")
    drv.add_argument("--realtime_rate", type=float, default=1.0,
                     help="pace the simulation at this multiple of real time (0: as fast as "
                          "possible; default 1, as a robot)")
    drv.add_argument("--json", action="store_true", help="print a JSON summary as the last line")
    drv.set_defaults(run=_sim_driver)

    col = commands.add_parser("collect", help="collect demonstrations from a simulated source")
    _add_scenario_arguments(col)
    col.add_argument("--source", required=True, choices=["human", "spacemouse", "handguided"])
    col.add_argument("--n", type=int, required=True, help="number of demos")
    col.add_argument("--seed", type=int, default=0, help="seed of the first demo")
    col.add_argument("--out", required=True, help="dataset file (.h5); appended to if it exists")
    col.add_argument("--reset_time", type=float, default=None,
                     help="simulated seconds to reset between attempts (for throughput); default: "
                          "the source's, from the paper's Table 1 (demos/collect.py)")
    col.add_argument("--json", action="store_true", help="print a JSON summary as the last line")
    col.set_defaults(run=_collect)

    sets = commands.add_parser(
        "paper-sets", help="the paper's human sets: 100 mixed, 20 library, 10 test trajectories")
    _add_scenario_arguments(sets)
    sets.add_argument("--out_dir", required=True, help="new folder for representation.h5, "
                      "library.h5 and test.h5")
    sets.add_argument("--seed", type=int, default=0)
    sets.add_argument("--representation", type=int, default=100, help="mixed-quality demos")
    sets.add_argument("--library", type=int, default=20, help="good demos for the library")
    sets.add_argument("--test", type=int, default=10, help="held-out good demos")
    sets.add_argument("--json", action="store_true", help="print a JSON summary as the last line")
    sets.set_defaults(run=_paper_sets)

    ing = commands.add_parser("ingest", help="turn recording directories into dataset trajectories")
    ing.add_argument("recordings", nargs="+", metavar="RECORDING_DIR",
                     help="recording directories (layout: mimictouch_drake/demos/ingest.py)")
    ing.add_argument("--out", required=True, help="dataset file (.h5); appended to if it exists")
    ing.add_argument("--json", action="store_true", help="print a JSON summary as the last line")
    ing.set_defaults(run=_ingest)

    data = commands.add_parser("dataset", help="inspect a dataset file")
    data_commands = data.add_subparsers(dest="dataset_command", required=True)
    info = data_commands.add_parser("info", help="counts, rates and window size of a dataset")
    info.add_argument("file", help="dataset file (.h5)")
    info.add_argument("--json", action="store_true", help="print the summary as JSON on the last line")
    info.set_defaults(run=_dataset_info)

    import importlib

    for name in _COMMAND_MODULES:
        importlib.import_module(name).add_commands(commands, _add_scenario_arguments, _load)
    return parser


def main(argv=None) -> int:
    import pydrake.common  # noqa: F401  (sets up Drake's logger, which we then quiet)

    # Drake's notices (e.g. that TAMSI, which a scenario may still pick, is deprecated).
    logging.getLogger("drake").setLevel(logging.ERROR)
    args = MakeParser().parse_args(argv)
    if getattr(args, "duration", None) is not None and args.duration <= 0:
        print("mimictouch: --duration must be > 0 s", file=sys.stderr)
        return 2
    previous = _end_on_sigterm()
    try:
        return args.run(args)
    except (ValueError, RuntimeError, OSError) as e:
        print(f"mimictouch {args.command}: {e}", file=sys.stderr)
        return 1
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _end_on_sigterm():
    """Makes SIGTERM end the command as an exception would, so that what is open is closed on the
    way out (rollout worker pools are terminated, not left running); returns the handler it
    replaced (None when this is not the main thread, where signals cannot be handled)."""
    if threading.current_thread() is not threading.main_thread():
        return None

    def end(signum, frame):
        raise SystemExit(128 + signum)

    return signal.signal(signal.SIGTERM, end)


if __name__ == "__main__":
    sys.exit(main())
