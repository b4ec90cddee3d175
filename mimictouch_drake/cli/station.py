"""`mimictouch simulate`, `diagram` and `sim-driver`: the station on a scenario."""

from __future__ import annotations

import argparse
from pathlib import Path

from mimictouch_drake.cli.common import (add_json_argument, add_scenario_arguments, load_scenario,
                                         positive_seconds, print_json)


def _simulate(args) -> int:
    from mimictouch_drake.files import WriteAtomically
    from mimictouch_drake.graphviz import WriteDiagramPicture
    from mimictouch_drake.simulation import InsertionEpisode

    scenario = load_scenario(args)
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
        from mimictouch_drake.data.sensor_files import SaveSensorFiles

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
    print_json(args, summary)
    return 0


def _diagram(args) -> int:
    from mimictouch_drake.graphviz import WriteDiagramPicture
    from mimictouch_drake.simulation import MakeInsertionDiagram

    diagram = MakeInsertionDiagram(load_scenario(args))
    for path in filter(None, (args.out, args.graphviz)):
        WriteDiagramPicture(diagram, path, max_depth=args.max_depth)
        print(f"wrote {path}")
    return 0


def _sim_driver(args) -> int:
    from mimictouch_drake.bench.sim_driver import RunSimDriver

    scenario = load_scenario(args)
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
    print_json(args, report)
    return 0


def add_commands(commands: argparse._SubParsersAction) -> None:
    sim = commands.add_parser("simulate", help="run the scripted insertion on a scenario")
    add_scenario_arguments(sim)
    sim.add_argument("--duration", type=positive_seconds, help="simulate this long (s) instead of one episode")
    sim.add_argument("--meshcat", action="store_true", help="show the simulation in Meshcat")
    sim.add_argument("--record", metavar="HTML", help="write a standalone Meshcat replay file")
    sim.add_argument("--save-sensors", dest="save_sensors", metavar="DIR",
                     help="write the tactile frames (PNG, contact sheet), the microphone's WAV and "
                          "spectrogram, and the raw streams into DIR")
    add_json_argument(sim)
    sim.set_defaults(run=_simulate)

    dia = commands.add_parser("diagram", help="write the Graphviz picture of the whole diagram")
    add_scenario_arguments(dia)
    dia.add_argument("--out", required=True, help="output file: .svg, .png or .dot")
    dia.add_argument("--max_depth", type=int, default=2, help="how deep to expand subdiagrams")
    dia.set_defaults(run=_diagram)

    drv = commands.add_parser(
        "sim-driver", help="run the simulated station behind the Franka drivers' LCM protocol "
                           "(PANDA_COMMAND/PANDA_STATUS), for the hardware station to drive")
    add_scenario_arguments(drv)
    drv.add_argument("--lcm_url", help="LCM URL (default: the scenario's hardware.lcm_url)")
    drv.add_argument("--duration", type=positive_seconds,
                     help="stop after this many simulated seconds (default: run until Ctrl-C)")
    drv.add_argument("--realtime_rate", type=float, default=1.0,
                     help="pace the simulation at this multiple of real time (0: as fast as "
                          "possible; default 1, as a robot)")
    add_json_argument(drv)
    drv.set_defaults(run=_sim_driver)
